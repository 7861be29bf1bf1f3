"""The bound model: the one door from a design to its backbone model.

A :class:`BoundModel` is a design's backbone model bound to that design, built once: the model
object (coordinates, capabilities), its parameter vector ``p`` (SI, read-only), and the model's
CasADi functions (built on first use, shared by every design of the same model and sizes). Every
analysis, the twin, the studies and the command line get the model through it: they ask the bound
model for the coordinates, the parameters and the evaluations instead of looking up the model from
the design's fields and rebuilding its parameter vector at every call.

:func:`bind_model` returns the same object for the same design instance (it is kept with the
design), so a design passed down through several layers is bound once. The design-level functions
of :mod:`cauto_opt.model.kinematics` and :mod:`cauto_opt.model.statics` accept a bound model
wherever they accept a design.

The bound model knows nothing of any one model's coordinates: the coordinate and parameter
layouts come from the model (:class:`~cauto_opt.model.backbone.CoordinateLayout`,
:meth:`~cauto_opt.model.backbone.BackboneModel.parameter_names`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import (
    BackboneModel,
    Capability,
    CoordinateLayout,
    ModelFunctions,
    backbone_model_for,
    evaluate_numpy,
    model_functions,
)
from cauto_opt.model.compile_cache import compiled_batch
from cauto_opt.model.configuration import (
    Evaluator,
    bending_coordinates_from_configuration,
    configuration_from_bending_coordinates,
)

if TYPE_CHECKING:
    from cauto_opt.model.design import Design

__all__ = ["BoundModel", "as_bound", "bending_angle_and_direction", "bind_model", "configuration_parts", "design_of"]

#: Attribute under which a design instance keeps its bound model (not a dataclass field: it takes
#: no part in equality, hashing, ``replace`` or the design's files).
_CACHE_ATTRIBUTE = "_cauto_bound_model"


@dataclass(frozen=True, eq=False)
class BoundModel:
    """A design's backbone model bound to the design (see the module docstring).

    Attributes
    ----------
    design : Design
    model : BackboneModel
        The model the design selects (``backbone_model``, ``vertebra_count``, its tendons).
    params : ndarray, shape (n_params,)
        The model's parameter vector of the design (SI; read-only).
    """

    design: Design
    model: BackboneModel
    params: np.ndarray = field(repr=False)

    @classmethod
    def of(cls, design: Design) -> BoundModel:
        """Bind a design's model (prefer :func:`bind_model`, which binds each design once)."""
        model = backbone_model_for(design)
        params = np.asarray(model.parameter_vector(design), dtype=float).copy()
        params.setflags(write=False)
        return cls(design=design, model=model, params=params)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the CasADi functions: they are megabytes for the vertebra chain (a
        design sent to a worker process carries its bound model) and the receiving process builds
        them on first use from its own cache (:func:`~cauto_opt.model.backbone.model_functions`)."""
        return {k: v for k, v in self.__dict__.items() if k != "functions"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        for key in ("params", "stiffness_scale"):
            if key in state:
                state[key].setflags(write=False)  # unpickled arrays come back writeable

    # Description --------------------------------------------------------------------------------
    @property
    def layout(self) -> CoordinateLayout:
        """The model's coordinate layout."""
        return self.model.layout

    @property
    def nq(self) -> int:
        """Number of generalised coordinates."""
        return self.model.nq

    @property
    def n_tendons(self) -> int:
        """Number of tendons."""
        return self.model.n_tendons

    @property
    def n_params(self) -> int:
        """Size of :attr:`params`."""
        return self.model.n_params

    @property
    def spec(self) -> str:
        """The ``--model`` text of the model."""
        return self.model.spec

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the :attr:`params` entries."""
        return self.model.parameter_names()

    def has(self, capability: Capability) -> bool:
        """Whether the model declares a closed form."""
        return self.model.has(capability)

    @functools.cached_property
    def functions(self) -> ModelFunctions:
        """The model's CasADi functions (built on first use; shared by models of the same sizes)."""
        return model_functions(self.model)

    @functools.cached_property
    def stiffness_scale(self) -> np.ndarray:
        """Diagonal of the backbone's stiffness at the straight pose, shape (nq,) (SI)."""
        out = np.asarray(self.model.stiffness_scale(list(self.params)), dtype=float)
        out.setflags(write=False)
        return out

    # Coordinates ----------------------------------------------------------------------------------
    def coordinates_from_bending_coordinates(self, b: Any) -> np.ndarray:
        """The model's coordinates at its uniform shape, shape (..., 4) -> (..., nq)."""
        return self.model.coordinates_from_bending_coordinates(b)

    def bending_coordinates_from_coordinates(self, q: Any) -> np.ndarray:
        """``(u_x, u_y, dl, dphi)`` of the model's coordinates, shape (..., nq) -> (..., 4)."""
        return self.model.bending_coordinates_from_coordinates(q)

    def coordinates_from_configuration(self, c: Any) -> np.ndarray:
        """The model's coordinates at its uniform shape from configurations (theta, phi, dl, dphi),
        shape (..., 4) -> (..., nq)."""
        return self.coordinates_from_bending_coordinates(bending_coordinates_from_configuration(c))

    def configuration_from_coordinates(self, q: Any) -> np.ndarray:
        """Configurations (theta, phi, dl, dphi) of the model's coordinates, shape (..., nq) -> (..., 4)."""
        return configuration_from_bending_coordinates(self.bending_coordinates_from_coordinates(q))

    def bending_vector(self, q: Any) -> np.ndarray:
        """Total bending vector ``(u_x, u_y)`` [rad] of coordinates q, shape (..., nq) -> (..., 2)."""
        return np.asarray(q, dtype=float)[..., self.layout.bending]

    def passive_coordinates(self, q: Any) -> np.ndarray:
        """The coordinates the tendons do not set directly, shape (..., nq) -> (..., nq - 2)."""
        return np.asarray(q, dtype=float)[..., self.layout.passive]

    def symbolic_coordinates(self, bending: Any, passive: Any) -> Any:
        """A CasADi column of the model's coordinates from the bending vector (2 entries) and the
        passive coordinates (nq - 2 entries, :attr:`CoordinateLayout.passive`), in the layout's order."""
        import casadi as ca

        entries: list[Any] = [None] * self.nq
        index = range(self.nq)
        for rows, part in ((index[self.layout.bending], bending), (index[self.layout.passive], passive)):
            if len(rows) != part.shape[0]:
                raise ValueError(f"{len(rows)} entries expected, got {part.shape[0]}")
            for k, j in enumerate(rows):
                entries[j] = part[k]
        return ca.vertcat(*entries)

    # Evaluations ----------------------------------------------------------------------------------
    def forward_kinematics(self, q: Any, evaluator: Evaluator = Evaluator.AUTO) -> tuple[np.ndarray, np.ndarray]:
        """Pose of {S} and tendon lengths at the model's coordinates, in any shape.

        Parameters
        ----------
        q : array_like, shape (..., nq)
            Coordinates of the model.
        evaluator : Evaluator
            ``AUTO``: compiled C code of the model's CasADi expressions when a compiler works, else
            numpy; ``COMPILED`` raises :class:`~cauto_opt.errors.CompileError` without one; ``NUMPY``.

        Returns
        -------
        T : ndarray, shape (..., 4, 4)
            Pose of {S} in {S0} [m].
        l : ndarray, shape (..., n)
            Tendon lengths [m].
        """
        model = self.model
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != model.nq:
            raise ValueError(f"coordinates must have shape (..., {model.nq}), got {q.shape}")
        lead = q.shape[:-1]
        if evaluator is not Evaluator.NUMPY:
            fast = compiled_batch(self.functions.fk_flat) if evaluator is Evaluator.COMPILED else compiled_model_fk(model)
            if fast is not None:
                flat = np.ascontiguousarray(q.reshape(-1, model.nq))
                t = np.empty((flat.shape[0], 4, 4))
                lengths = np.empty((flat.shape[0], model.n_tendons))
                fast(flat, self.params, t, lengths)
                return t.reshape(lead + (4, 4)), lengths.reshape(lead + (model.n_tendons,))
        kin = evaluate_numpy(model, q, self.params)
        t = np.zeros(lead + (4, 4))
        for k in range(9):
            t[..., k // 3, k % 3] = kin.rotation[k]
        for k in range(3):
            t[..., k, 3] = kin.translation[k]
        t[..., 3, 3] = 1.0
        lengths = np.stack([np.broadcast_to(x, lead) for x in kin.tendon_lengths], axis=-1)
        return t, lengths

    def elastic_energy(self, q: Any) -> np.ndarray:
        """Elastic energy of the backbone [J] at coordinates q, shape (..., nq) -> (...)."""
        from cauto_opt.model.backend import NUMPY

        q = np.asarray(q, dtype=float)
        return np.asarray(self.model.elastic_energy([q[..., i] for i in range(self.nq)], [float(x) for x in self.params], NUMPY))


@functools.lru_cache(maxsize=32)
def compiled_model_fk(model: BackboneModel) -> Any:
    """The compiled batch FK of a model, or None when no library can be built (logged by the cache)."""
    try:
        return compiled_batch(model_functions(model).fk_flat)
    except CompileError:
        return None


def bind_model(design: Design | BoundModel) -> BoundModel:
    """The design's bound model, built on the first call for a design instance and kept with it.

    A bound model passed in is returned as it is, so a function may take either.
    """
    if isinstance(design, BoundModel):
        return design
    cached = design.__dict__.get(_CACHE_ATTRIBUTE)
    if cached is None:
        cached = BoundModel.of(design)
        # A frozen dataclass refuses setattr; the instance dictionary takes the cache the way
        # functools.cached_property does. Not a field: equality, hashing and files ignore it.
        design.__dict__[_CACHE_ATTRIBUTE] = cached
    return cached


#: Another name for :func:`bind_model`, for functions that accept a design or a bound model.
as_bound = bind_model


def design_of(design: Design | BoundModel) -> Design:
    """The design of a design or a bound model."""
    return design.design if isinstance(design, BoundModel) else design


def configuration_parts(c: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(theta, phi, dl, dphi)`` of configurations [rad, rad, m, rad], shape (..., 4) -> four of shape (...)
    (the order of :func:`~cauto_opt.model.kinematics.bending_coordinates_from_configuration`)."""
    c = np.asarray(c, dtype=float)
    if c.ndim == 0 or c.shape[-1] != 4:
        raise ValueError(f"configurations must have shape (..., 4), got {c.shape}")
    return c[..., 0], c[..., 1], c[..., 2], c[..., 3]


def bending_angle_and_direction(u: Any) -> tuple[np.ndarray, np.ndarray]:
    """Bending angle theta >= 0 and direction phi in [0, 2 pi) [rad] of bending vectors ``(u_x, u_y)``,
    shape (..., 2) -> (...), (...) (as :func:`~cauto_opt.model.kinematics.configuration_from_bending_coordinates`)."""
    u = np.asarray(u, dtype=float)
    b = np.zeros(u.shape[:-1] + (CoordinateLayout.bending_coordinates.stop,))
    b[..., CoordinateLayout.bending] = u
    c = configuration_from_bending_coordinates(b)
    return c[..., 0], c[..., 1]
