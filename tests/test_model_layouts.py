"""Each backbone model declares its own coordinates and parameters; the registry alone names the models."""

import numpy as np
import pytest

from cauto_opt.model.backbone import BackboneModel, CoordinateLayout, ParameterLayout, model_class
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import BACKBONE_MODEL_NAMES, load_design
from cauto_opt.model.registry import MODEL_REGISTRY


@pytest.mark.parametrize("name", list(MODEL_REGISTRY))
def test_every_registered_model_declares_its_parameter_layout(name):
    cls = model_class(name)
    assert isinstance(cls.parameters, ParameterLayout)
    bm = bind_model(load_design("larmbot").replace(backbone_model=name))
    # the layout's names, size, vector and split agree with each other (reference: the design's own fields)
    assert len(bm.parameter_names) == bm.n_params == bm.params.shape[0]
    split = bm.model.split_parameters(list(bm.params))
    assert split["vertebra_mass"] == bm.design.vertebra_mass_kg
    assert isinstance(bm.layout, CoordinateLayout) and bm.layout.nq == bm.nq


def test_a_model_without_a_parameter_layout_is_refused_when_defined():
    with pytest.raises(TypeError, match="must declare its parameters"):

        class Undeclared(BackboneModel):  # every abstract method implemented, no ``parameters``
            layout = CoordinateLayout(names=("u_x", "u_y", "dl", "dphi"), units=("rad", "rad", "m", "rad"))

            def kinematics(self, q, p, ops=None):
                raise NotImplementedError

            def elastic_energy(self, q, p, ops=None):
                raise NotImplementedError

            def stiffness_scale(self, p):
                raise NotImplementedError

            def coordinates_from_bending_coordinates(self, b):
                return np.asarray(b)

            def joint_profile(self, q):
                raise NotImplementedError


def test_the_design_accepts_exactly_the_registered_names():
    assert BACKBONE_MODEL_NAMES == tuple(MODEL_REGISTRY)
    d = load_design("larmbot")
    for name in MODEL_REGISTRY:
        assert d.replace(backbone_model=name).backbone_model == name
