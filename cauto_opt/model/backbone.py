"""Backbone models behind one interface: what every analysis may know about a model of the torso.

A *backbone model* maps generalised coordinates ``q`` (size ``nq``) and a parameter vector ``p``
(size ``n_params``; :meth:`BackboneModel.parameter_vector` of a design) to

* the pose of {S} (the upper disk) in {S0},
* the tendon lengths,
* the positions of the vertebra disks (their weights enter the statics when they have mass),
* the elastic energy of the backbone,

written once against :mod:`cauto_opt.model.backend` so the same code gives numpy values (batch
evaluation) and CasADi expressions (Jacobians by automatic differentiation, statics, IK, code
generation). Statics, IK, wrench feasibility, workspaces, trajectories and studies are built from
these four maps only, so a new model is one new module plus one entry in :data:`cauto_opt.model.registry.MODEL_REGISTRY`.

Coordinate layout shared by every model
---------------------------------------
The first four coordinates have one meaning in every model, the *bending coordinates*
``(u_x, u_y, dl, dphi)``: the total bending vector ``theta (cos phi, sin phi)`` [rad], the total
elongation [m] and the total torsion [rad]. A pose "theta, phi" of the CLI, the IK targets, the
wrench maps and the trajectories is always a value of ``(u_x, u_y)``. Models with an internal shape
(the vertebra chain) append *shape coordinates* after them (``layout.shape``); a model without
(constant curvature) has none. The tendons act on the bending coordinates; the backbone closes the
others by deflecting. Analyses take index ranges from :class:`CoordinateLayout`, never literal
slices.

Capabilities
------------
A closed form that holds for one model only is declared by a :class:`Capability`; analyses use it
when present and a generic numerical fallback otherwise.
"""

from __future__ import annotations

import abc
import enum
import functools
import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.backend import CASADI, NUMPY, Ops
from cauto_opt.model.registry import MODEL_REGISTRY

__all__ = [
    "BackboneModel",
    "Capability",
    "CoordinateLayout",
    "MODEL_REGISTRY",
    "ModelFunctions",
    "ParameterLayout",
    "TENDON_BACKBONE_PARAMETERS",
    "TendonBackboneParameters",
    "Kinematics",
    "backbone_model_for",
    "model_class",
    "model_functions",
    "moment_generalised_force",
    "parse_model_spec",
    "symbolic_kinematics",
]


#: Number of bending coordinates shared by every model: (u_x, u_y, dl, dphi).
N_BENDING_COORDINATES = 4


class Capability(enum.Enum):
    """Closed forms that an analysis may use for a model that declares them."""

    #: Tendon lengths are affine in (u_x, u_y, dl) at fixed torsion with no shape coordinates
    #: (servo angles affine in the bending vector; the workspace border and tendon inverse in
    #: closed form).
    AFFINE_TENDON_LENGTHS = "affine_tendon_lengths"
    #: The model has closed forms of its pose, tendon lengths and their Jacobians in the bending
    #: coordinates, with no shape coordinates (the single arc of :mod:`cauto_opt.model.arc`): it
    #: implements the ``closed_form_*`` methods and :meth:`BackboneModel.compiled_configuration_fk`,
    #: which the design-level functions of :mod:`cauto_opt.model.kinematics` call instead of the
    #: model's generic functions.
    ARC_KINEMATICS = "arc_kinematics"


@dataclass(frozen=True)
class CoordinateLayout:
    """Names, units and index ranges of a model's generalised coordinates.

    Attributes
    ----------
    names : tuple of str, shape (nq,)
    units : tuple of str, shape (nq,)
        SI units (``rad`` or ``m``).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def nq(self) -> int:
        """Number of generalised coordinates."""
        return len(self.names)

    #: Total bending vector (u_x, u_y) [rad]: the coordinates the tendons actuate.
    bending: ClassVar[slice] = slice(0, 2)
    #: Total elongation dl [m].
    elongation: ClassVar[int] = 2
    #: Total torsion dphi [rad].
    twist: ClassVar[int] = 3
    #: The four bending coordinates (u_x, u_y, dl, dphi).
    bending_coordinates: ClassVar[slice] = slice(0, N_BENDING_COORDINATES)

    @property
    def passive(self) -> slice:
        """Every coordinate that the tendons do not set directly (all but the bending vector)."""
        return slice(2, self.nq)

    @property
    def shape(self) -> slice:
        """Internal shape coordinates (empty for a model without internal shape)."""
        return slice(N_BENDING_COORDINATES, self.nq)


@dataclass(frozen=True)
class Kinematics:
    """Model outputs at one coordinate vector, as backend values (numpy arrays or CasADi SX).

    Attributes
    ----------
    rotation : tuple, length 9
        Row-major rotation of {S} in {S0}.
    translation : tuple, length 3
        Origin of {S} in {S0} [m].
    tendon_lengths : tuple, length n
        [m].
    disk_positions : tuple of 3-tuples, length N
        Centres of the vertebra disks above the base (disk N is the origin of {S}) [m]: where their
        weights act.
    """

    rotation: tuple[Any, ...]
    translation: tuple[Any, ...]
    tendon_lengths: tuple[Any, ...]
    disk_positions: tuple[tuple[Any, Any, Any], ...]


class ParameterLayout(abc.ABC):
    """The parameter vector a model declares: its entries' names and how a design fills them.

    Each model names its layout in its class attribute ``parameters``; a model that needs another
    design quantity (a shear stiffness, a second section) declares a layout of its own. Every layout
    has an entry ``vertebra_mass`` in :meth:`split` (the weight of each disk, 0 for weightless disks).
    """

    @abc.abstractmethod
    def names(self, n_tendons: int) -> tuple[str, ...]:
        """Names of the entries, with their units in the name."""

    def size(self, n_tendons: int) -> int:
        """Number of entries."""
        return len(self.names(n_tendons))

    @abc.abstractmethod
    def vector(self, design: Any) -> np.ndarray:
        """The entries of a design (SI), shape (size,)."""

    @abc.abstractmethod
    def split(self, p: Any, n_tendons: int) -> dict[str, Any]:
        """Named views of a parameter vector (numpy values or CasADi entries)."""


class TendonBackboneParameters(ParameterLayout):
    """``[ell, r, alpha_1..n, k_b, k_c, k_t, m_v]``: the geometry of the backbone and its tendons, the
    backbone's bending, axial and torsional stiffness for its whole length, and the disk mass (SI).
    The layout of the constant-curvature, vertebra-chain and Cosserat-rod models."""

    def names(self, n_tendons: int) -> tuple[str, ...]:
        return (
            "backbone_length_m",
            "tendon_radius_m",
            *(f"tendon_angle_rad[{i + 1}]" for i in range(n_tendons)),
            "bending_stiffness_Nm_per_rad",
            "axial_stiffness_N_per_m",
            "torsional_stiffness_Nm_per_rad",
            "vertebra_mass_kg",
        )

    def size(self, n_tendons: int) -> int:
        return 6 + n_tendons

    def vector(self, design: Any) -> np.ndarray:
        return np.concatenate(
            [
                design.geometry_vector(),
                [
                    design.bending_stiffness_Nm_per_rad,
                    design.axial_stiffness_N_per_m,
                    design.torsional_stiffness_Nm_per_rad,
                    design.vertebra_mass_kg,
                ],
            ]
        )

    def split(self, p: Any, n_tendons: int) -> dict[str, Any]:
        n = n_tendons
        return {
            "ell": p[0],
            "radius": p[1],
            "angles": [p[2 + i] for i in range(n)],
            "kb": p[2 + n],
            "kc": p[3 + n],
            "kt": p[4 + n],
            "vertebra_mass": p[5 + n],
        }


#: The layout of the models whose parameters are the tendon backbone's (``TendonBackboneParameters``).
TENDON_BACKBONE_PARAMETERS = TendonBackboneParameters()


@dataclass(frozen=True)
class BackboneModel(abc.ABC):
    """A model of the backbone (see the module docstring).

    Attributes
    ----------
    n_tendons : int
        Number of tendons n.
    vertebra_count : int
        Number N of vertebra disks above the base: the chain's bodies (``vertebrae``) or the points
        at which the disks' weights act (``constant_curvature``).
    disk_weights : bool
        Whether the statics count the disks' weights (designs with ``vertebra_mass_kg > 0``); without,
        the expressions carry no disk terms at all (cheaper for weightless disks).
    """

    n_tendons: int = 4
    vertebra_count: int = 8
    disk_weights: bool = True

    name: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[Capability]] = frozenset()
    #: The model's parameter vector (every concrete model declares one).
    parameters: ClassVar[ParameterLayout]

    # Description -------------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def layout(self) -> CoordinateLayout:
        """The coordinate layout."""

    @property
    def nq(self) -> int:
        """Number of generalised coordinates."""
        return self.layout.nq

    @property
    def spec(self) -> str:
        """The ``--model`` text that selects this model (``vertebrae:8``, ``constant_curvature``)."""
        return self.name

    @property
    def key(self) -> str:
        """A C-identifier-safe key of the model and its sizes (cache and symbol names)."""
        return f"{self.name}_{self.n_tendons}t_{self.vertebra_count}v{'' if self.disk_weights else '0'}"

    def has(self, capability: Capability) -> bool:
        """Whether the model declares a closed form."""
        return capability in self.capabilities

    # Parameters: declared by each model (its ``parameters``) ------------------------------------
    def parameter_names(self) -> tuple[str, ...]:
        """Names of :meth:`parameter_vector` entries."""
        return self.parameters.names(self.n_tendons)

    @property
    def n_params(self) -> int:
        """Size of the parameter vector."""
        return self.parameters.size(self.n_tendons)

    def parameter_vector(self, design: Any) -> np.ndarray:
        """The model's parameter vector of a design (SI), shape (n_params,)."""
        return self.parameters.vector(design)

    def split_parameters(self, p: Any, n: int | None = None) -> dict[str, Any]:
        """Named views of a parameter vector (numpy or CasADi entries), by the model's layout."""
        return self.parameters.split(p, self.n_tendons if n is None else n)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # ABCMeta fills __abstractmethods__ after this hook: ask the methods themselves
        abstract = any(getattr(getattr(cls, name, None), "__isabstractmethod__", False) for name in dir(cls) if not name.startswith("__"))
        if not abstract and not isinstance(getattr(cls, "parameters", None), ParameterLayout):
            raise TypeError(f"backbone model {cls.__name__} must declare its parameters (a ParameterLayout class attribute)")

    # The model ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def kinematics(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Kinematics:
        """Pose of {S}, tendon lengths and disk positions.

        Parameters
        ----------
        q : sequence of backend values, length nq
            Generalised coordinates (one entry per coordinate, each of shape (...)).
        p : sequence of backend values, length n_params
        """

    @abc.abstractmethod
    def elastic_energy(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Any:
        """Elastic energy of the backbone [J]."""

    @abc.abstractmethod
    def stiffness_scale(self, p: Any) -> list[Any]:
        """Diagonal of the backbone's stiffness at the straight pose, one entry per coordinate.

        Used to scale residuals (each row in units of its coordinate); the first four entries are
        ``k_b, k_b, k_c, k_t`` for every model.
        """

    # Coordinates <-> the paper's configuration ----------------------------------------------------
    @abc.abstractmethod
    def coordinates_from_bending_coordinates(self, b: Any) -> np.ndarray:
        """The model's coordinates for bending coordinates ``b`` with a uniform shape.

        Parameters
        ----------
        b : array_like, shape (..., 4)
            (u_x, u_y, dl, dphi) [rad, rad, m, rad].

        Returns
        -------
        q : ndarray, shape (..., nq)
        """

    def bending_coordinates_from_coordinates(self, q: Any) -> np.ndarray:
        """The bending coordinates ``(u_x, u_y, dl, dphi)`` of coordinates q, shape (..., nq) -> (..., 4)."""
        return np.asarray(q, dtype=float)[..., : N_BENDING_COORDINATES]

    @abc.abstractmethod
    def joint_profile(self, q: Any) -> np.ndarray:
        """Per-joint deflection of coordinates q.

        Returns
        -------
        profile : ndarray, shape (..., N, 4)
            Per joint (or arc segment), in the order of the bending coordinates: bending vector
            x, y [rad], axial slide [m], twist [rad].
        """


    # Closed forms (Capability.ARC_KINEMATICS) --------------------------------------------------
    def closed_form_pose(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        """Rotation (row-major 9-tuple) and translation (3-tuple) of {S} at bending coordinates,
        each entry of shape (...), numpy; only for a model with ``ARC_KINEMATICS``."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")

    def closed_form_tendon_lengths(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[Any, ...]:
        """Tendon lengths (n-tuple of shape (...)) [m] at bending coordinates; ``ARC_KINEMATICS`` only."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")

    def closed_form_fk(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]:
        """:meth:`closed_form_pose` and :meth:`closed_form_tendon_lengths` together (shared work)."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")

    def closed_form_jacobians(self, b: np.ndarray, p: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pose Jacobian (m, 6, 4) and tendon-length Jacobian (m, n, 4) at bending coordinates
        b (m, 4); ``ARC_KINEMATICS`` only."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")

    def compiled_configuration_fk(self) -> Any:
        """A compiled batch FK of configurations ``(q (m, 4), compiled_configuration_fk_parameters(p),
        T (m, 4, 4), l (m, n))``, or None when it cannot be built; ``ARC_KINEMATICS`` only."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")

    def compiled_configuration_fk_parameters(self, p: np.ndarray) -> np.ndarray:
        """The parameters :meth:`compiled_configuration_fk` takes, from the parameter vector."""
        raise NotImplementedError(f"the {self.name} model has no closed-form kinematics")


def _load_class(name: str) -> type[BackboneModel]:
    module, cls = MODEL_REGISTRY[name].split(":")
    return getattr(importlib.import_module(module), cls)


def model_class(name: str) -> type[BackboneModel]:
    """The class of the registered model ``name`` (a key of :data:`MODEL_REGISTRY`): its name and
    capabilities without building an instance."""
    return _load_class(name)


def parse_model_spec(spec: str, field: str = "--model") -> tuple[str, int | None]:
    """``"vertebrae:12"`` -> ``("vertebrae", 12)``; ``"constant_curvature"`` -> ``(..., None)``.

    Raises
    ------
    InputError
        Unknown name, or a count that is not an integer in [1, 200].
    """
    from cauto_opt.model.design import VERTEBRA_COUNT_MAX

    allowed = f"one of {', '.join(MODEL_REGISTRY)}, optionally with ':N' vertebrae (N an integer in [1, {VERTEBRA_COUNT_MAX}])"
    if not isinstance(spec, str):
        raise InputError(field, spec, allowed)
    name, _, count = spec.strip().partition(":")
    if name not in MODEL_REGISTRY:
        raise InputError(field, spec, allowed)
    if not count:
        return name, None
    try:
        n = int(count)
    except ValueError:
        raise InputError(field, spec, allowed) from None
    if not 1 <= n <= VERTEBRA_COUNT_MAX:
        raise InputError(field, spec, allowed)
    return name, n


@functools.lru_cache(maxsize=64)
def _instantiate(name: str, n_tendons: int, vertebra_count: int, disk_weights: bool = True) -> BackboneModel:
    return _load_class(name)(n_tendons=n_tendons, vertebra_count=vertebra_count, disk_weights=disk_weights)


def backbone_model_for(design: Any) -> BackboneModel:
    """The backbone model a design selects (``backbone_model``, ``vertebra_count``, its tendons)."""
    return _instantiate(design.backbone_model, design.n_tendons, design.vertebra_count, design.vertebra_mass_kg > 0.0)


# --------------------------------------------------------------------------------------------------
# CasADi functions of a model, built once per model and cached
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModelFunctions:
    """CasADi functions of one model (built once, cached by :func:`model_functions`).

    Attributes
    ----------
    fk : casadi.Function
        ``(q, p) -> (R (3, 3), t (3,), l (n,))``.
    fk_flat : casadi.Function
        ``(q, p) -> (T (16,) row-major, l (n,))``, the form the compiled batch evaluator runs.
    jacobians : casadi.Function
        ``(q, p) -> (J_pose (6, nq) vec, J_l (n, nq) vec)``; ``J_pose`` maps dq to the spatial twist
        (velocity of the origin of {S}, angular velocity), components in {S0}.
    disks : casadi.Function
        ``(q, p) -> positions (3, N)`` of the disk centres.
    """

    fk: ca.Function
    fk_flat: ca.Function
    jacobians: ca.Function
    disks: ca.Function


def symbolic_kinematics(model: BackboneModel, q: Any, p: Any, jacobians: bool = True) -> dict[str, Any]:
    """CasADi matrices ``R`` (3, 3), ``t`` (3,), ``l`` (n,), ``disks`` (list of (3,)) and, with
    ``jacobians``, ``J_pose`` (6, nq) and ``J_l`` (n, nq), for CasADi symbols ``q`` (nq,) and ``p``
    (n_params,)."""
    kin = model.kinematics([q[i] for i in range(model.nq)], [p[i] for i in range(model.n_params)], CASADI)
    rot = ca.vertcat(*[ca.horzcat(*kin.rotation[3 * i : 3 * i + 3]) for i in range(3)])
    t = ca.vertcat(*kin.translation)
    lengths = ca.vertcat(*kin.tendon_lengths)
    disks = [ca.vertcat(*d) for d in kin.disk_positions]
    out = {"R": rot, "t": t, "l": lengths, "disks": disks}
    if jacobians:
        j_t = ca.jacobian(t, q)
        omega_cols = []
        for k in range(model.nq):
            dr = ca.reshape(ca.jacobian(rot, q[k]), 3, 3)
            w = dr @ rot.T
            omega_cols.append(ca.vertcat(w[2, 1], w[0, 2], w[1, 0]))
        out["J_pose"] = ca.vertcat(j_t, ca.horzcat(*omega_cols))
        out["J_l"] = ca.jacobian(lengths, q)
    return out


def moment_generalised_force(rot: Any, q: Any, moment: Any) -> Any:
    """``J_omega(q)^T W``: the generalised force of a moment W (3,) on the body with rotation ``rot(q)``.

    With ``omega_k = vee(dR/dq_k R^T)``, ``W . omega_k = <M R, dR/dq_k>`` (Frobenius) for the matrix
    M holding W at the entries that ``vee`` reads, so the product is one reverse-mode sweep
    (``jtimes``) with the seed ``M R`` held fixed; no Jacobian of R is formed.
    """
    m = ca.SX.zeros(3, 3) if isinstance(moment, ca.SX) or isinstance(rot, ca.SX) else ca.MX.zeros(3, 3)
    m[2, 1] = moment[0]
    m[0, 2] = moment[1]
    m[1, 0] = moment[2]
    return ca.jtimes(ca.vec(rot), q, ca.vec(m @ rot), True)


@functools.lru_cache(maxsize=32)
def model_functions(model: BackboneModel) -> ModelFunctions:
    """The CasADi functions of a model (built on first use)."""
    q = ca.SX.sym("q", model.nq)
    p = ca.SX.sym("p", model.n_params)
    e = symbolic_kinematics(model, q, p)
    t_mat = ca.vertcat(ca.horzcat(e["R"], e["t"]), ca.horzcat(0, 0, 0, 1))
    return ModelFunctions(
        fk=ca.Function("backbone_fk", [q, p], [e["R"], e["t"], e["l"]], ["q", "p"], ["R", "t", "l"]),
        fk_flat=ca.Function("cauto_fk", [q, p], [ca.vec(t_mat.T), e["l"]], ["q", "p"], ["T", "l"]),
        jacobians=ca.Function(
            "backbone_jacobians", [q, p], [ca.vec(e["J_pose"]), ca.vec(e["J_l"])], ["q", "p"], ["J_pose", "J_l"]
        ),
        disks=ca.Function("backbone_disks", [q, p], [ca.horzcat(*e["disks"])], ["q", "p"], ["disks"]),
    )


def evaluate_numpy(model: BackboneModel, q: Any, p: Any) -> Kinematics:
    """numpy evaluation of :meth:`BackboneModel.kinematics` on a batch ``q`` (..., nq)."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != model.nq:
        raise ValueError(f"coordinates must have shape (..., {model.nq}), got {q.shape}")
    return model.kinematics([q[..., i] for i in range(model.nq)], [float(x) for x in p], NUMPY)
