"""The registry of backbone models: the one place that names them.

A new backbone model is one module defining a :class:`~cauto_opt.model.backbone.BackboneModel`
subclass plus one line here. Every list of model names (the design's ``backbone_model`` field, the
``--model`` option, the comparisons over every model) is read from this mapping; nothing else
writes a model's name out. The module imports nothing, so every layer may read it.
"""

from __future__ import annotations

__all__ = ["MODEL_REGISTRY", "model_names"]

#: Name -> "module:class" of every backbone model.
MODEL_REGISTRY: dict[str, str] = {
    "constant_curvature": "cauto_opt.model.constant_curvature:ConstantCurvature",
    "vertebrae": "cauto_opt.model.vertebrae:Vertebrae",
    "cosserat": "cauto_opt.model.cosserat:Cosserat",
}


def model_names() -> tuple[str, ...]:
    """The registered model names, in registration order."""
    return tuple(MODEL_REGISTRY)
