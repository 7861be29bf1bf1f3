"""The bound model: one per design instance, the model's own parameter vector, picklable for the
study's spawned workers, invisible to the design's equality, and interchangeable with its design in
every design-level kinematics function (over every registered model)."""

import multiprocessing
import pickle

import numpy as np
import pytest

from cauto_opt.model import kinematics as km
from cauto_opt.model.backbone import MODEL_REGISTRY, backbone_model_for
from cauto_opt.model.bound import BoundModel, bending_angle_and_direction, bind_model, design_of
from cauto_opt.model.design import PRESETS, design_to_dict
from cauto_opt.model.statics import batch_forward_kinematics

MODELS = sorted(MODEL_REGISTRY)


def _design(name: str):
    return PRESETS["larmbot"].replace(backbone_model=name)


def test_one_bound_model_per_design_instance(preset):
    bm = bind_model(preset)
    assert bind_model(preset) is bm
    assert bind_model(bm) is bm  # a bound model passed in is returned as it is
    assert bm.design is preset and design_of(bm) is preset and design_of(preset) is preset
    other = preset.replace(backbone_length_m=preset.backbone_length_m - 0.002)
    bo = bind_model(other)
    assert bo is not bm and bo.design is other
    # an equal copy is another instance: its own bound model, equal parameters
    copy = preset.replace()
    assert copy == preset and bind_model(copy) is not bm
    np.testing.assert_array_equal(bind_model(copy).params, bm.params)


@pytest.mark.parametrize("name", MODELS)
def test_params_are_the_models_parameter_vector(name):
    d = _design(name)
    bm = bind_model(d)
    model = backbone_model_for(d)
    assert type(bm.model) is type(model) and bm.model.spec == model.spec
    np.testing.assert_array_equal(bm.params, model.parameter_vector(d))
    assert bm.params.shape == (bm.n_params,) and len(bm.parameter_names) == bm.n_params
    assert not bm.params.flags.writeable
    with pytest.raises(ValueError):
        bm.params[0] = 1.0
    # a changed design key reaches the parameters of the new design's bound model only
    k = bm.parameter_names.index("backbone_length_m")
    moved = bind_model(d.replace(backbone_length_m=d.backbone_length_m - 0.002))
    assert moved.params[k] == pytest.approx(bm.params[k] - 0.002, abs=1e-15)
    assert bm.params[k] == d.backbone_length_m


def test_equality_and_hash_of_designs_ignore_the_bound_model(preset):
    fresh = preset.replace()
    before = (hash(fresh), design_to_dict(fresh))
    bound = preset.replace()
    bind_model(bound).functions  # noqa: B018 (builds and keeps the CasADi functions too)
    assert bound == fresh and fresh == bound and hash(bound) == hash(fresh) == before[0]
    assert design_to_dict(bound) == before[1]
    assert {bound: 1}[fresh] == 1
    # replace() never carries the bound model over
    assert "_cauto_bound_model" not in bound.replace(name="other").__dict__


def test_pickle_keeps_the_binding_and_leaves_the_functions_behind(rng):
    d = _design("vertebrae")
    bm = bind_model(d)
    q = rng.uniform(-0.2, 0.2, (5, bm.nq))
    t_ref, l_ref = bm.forward_kinematics(q)
    bm.functions  # noqa: B018
    bm.stiffness_scale  # noqa: B018
    back = pickle.loads(pickle.dumps(d))
    b2 = bind_model(back)
    assert back == d and b2.design is back  # the unpickled design keeps its (unpickled) bound model
    assert "functions" not in b2.__dict__  # rebuilt on first use, not carried (megabytes for the chain)
    assert not b2.params.flags.writeable and not b2.stiffness_scale.flags.writeable
    np.testing.assert_array_equal(b2.params, bm.params)
    t2, l2 = b2.forward_kinematics(q)
    np.testing.assert_array_equal(t2, t_ref)
    np.testing.assert_array_equal(l2, l_ref)
    assert len(pickle.dumps(bm)) < 20_000


@pytest.mark.parametrize("name", ["constant_curvature", "vertebrae"])
def test_bound_model_works_in_a_spawned_process(name, rng):
    """The study's workers are spawned: a bound model sent there evaluates as here (forward
    kinematics through numpy, the pose Jacobian through the CasADi functions built there)."""
    bm = bind_model(_design(name))
    q = rng.uniform(-0.2, 0.2, (4, bm.nq))
    b = np.column_stack([rng.uniform(-0.3, 0.3, (4, 2)), rng.uniform(-1e-3, 1e-3, 4), rng.uniform(-0.1, 0.1, 4)])
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        (t, lengths), jac = pool.starmap(batch_forward_kinematics, [(bm, q)])[0], pool.starmap(km.pose_jacobian, [(bm, b)])[0]
    t_ref, l_ref = bm.forward_kinematics(q)
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(lengths, l_ref)
    np.testing.assert_allclose(jac, km.pose_jacobian(bm, b), rtol=0, atol=1e-15)


def _random_configurations(rng, m: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0.0, 0.4, m), rng.uniform(0.0, 2 * np.pi, m), rng.uniform(-2e-3, 2e-3, m),
                            rng.uniform(-0.2, 0.2, m)])  # fmt: skip


#: Every design-level function of cauto_opt.model.kinematics, called with (design or bound model, sample).
KINEMATICS = {
    "transform_from_bending_coordinates": lambda d, c: km.transform_from_bending_coordinates(d, km.bending_coordinates_from_configuration(c)),
    "tendon_lengths_from_bending_coordinates": lambda d, c: km.tendon_lengths_from_bending_coordinates(d, km.bending_coordinates_from_configuration(c)),
    "forward_kinematics_from_configuration": lambda d, c: km.forward_kinematics_from_configuration(d, c),
    "transform_from_configuration": km.transform_from_configuration,
    "rotation_from_configuration": km.rotation_from_configuration,
    "position_from_configuration": km.position_from_configuration,
    "tendon_lengths_from_configuration": km.tendon_lengths_from_configuration,
    "configuration_from_tendon_lengths": lambda d, c: km.configuration_from_tendon_lengths(
        d, km.tendon_lengths_from_configuration(PRESETS["larmbot"].replace(backbone_model=design_of(d).backbone_model), c), c[:, 3]),
    "pose_jacobian": lambda d, c: km.pose_jacobian(d, km.bending_coordinates_from_configuration(c)),
    "tendon_length_jacobian": lambda d, c: km.tendon_length_jacobian(d, km.bending_coordinates_from_configuration(c)),
}


def _arrays(out):
    if isinstance(out, tuple):
        return [np.asarray(x) for x in out]
    if isinstance(out, km.TendonInverse):
        return [out.configuration, out.residual_m, out.consistent]
    return [np.asarray(out)]


def test_every_design_level_kinematics_function_is_covered():
    """The table above names every public function of the module that takes a design first."""
    import inspect

    takes_design = {n for n in km.__all__ if inspect.isfunction(f := getattr(km, n)) and next(iter(inspect.signature(f).parameters)) == "design"}
    assert takes_design == set(KINEMATICS)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("function", sorted(KINEMATICS))
def test_design_and_bound_model_give_identical_kinematics(name, function):
    """Reference: the same function given the design itself (a fresh instance each call, so the
    design path binds on its own) and given one bound model: bit-identical results."""
    rng = np.random.default_rng(20261222)
    c = _random_configurations(rng, 6)
    print(f"{name} {function}: configurations (theta, phi, dl, dphi) =\n{np.array2string(c, precision=4)}")
    bm = BoundModel.of(_design(name))
    via_design = _arrays(KINEMATICS[function](_design(name), c))
    via_bound = _arrays(KINEMATICS[function](bm, c))
    assert len(via_design) == len(via_bound)
    for a, b in zip(via_design, via_bound, strict=True):
        np.testing.assert_array_equal(a, b)
        assert np.all(np.isfinite(a.astype(float)))


def test_bending_angle_and_direction_matches_the_configuration_converter(rng):
    """Reference: theta = |u|, phi = atan2(u_y, u_x) mod 2 pi written out, and phi = 0 at u = 0
    (the convention of configuration_from_bending_coordinates)."""
    u = np.vstack([rng.uniform(-1.0, 1.0, (50, 2)), [[0.0, 0.0], [-0.3, 0.0], [0.0, -0.2]]])
    theta, phi = bending_angle_and_direction(u)
    np.testing.assert_allclose(theta, np.hypot(u[:, 0], u[:, 1]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(phi, np.mod(np.arctan2(u[:, 1], u[:, 0]), 2 * np.pi), rtol=0, atol=1e-15)
    assert phi[50] == 0.0 and 0.0 <= phi.min() and phi.max() < 2 * np.pi
    t1, p1 = bending_angle_and_direction(u[3])
    assert t1.shape == () and t1 == theta[3] and p1 == phi[3]


def test_symbolic_coordinates_follow_the_layout():
    """Reference: the layout's own index ranges (bending vector, then the passive coordinates)."""
    import casadi as ca

    bm = bind_model(_design("vertebrae"))
    passive = np.arange(3.0, 3.0 + bm.nq - 2)
    q = np.asarray(ca.DM(bm.symbolic_coordinates(ca.DM([1.0, 2.0]), ca.DM(passive)))).ravel()
    expected = np.zeros(bm.nq)
    expected[bm.layout.bending] = [1.0, 2.0]
    expected[bm.layout.passive] = passive
    np.testing.assert_array_equal(q, expected)
    with pytest.raises(ValueError):
        bm.symbolic_coordinates(ca.DM([1.0, 2.0]), ca.DM(passive[:-1]))


def test_configuration_parts_are_in_the_converters_order(rng):
    """Reference: bending_coordinates_from_configuration's own formula, (theta cos phi, theta sin phi, dl, dphi)."""
    from cauto_opt.model.bound import configuration_parts

    c = _random_configurations(rng, 20).reshape(4, 5, 4)
    theta, phi, dl, dphi = configuration_parts(c)
    assert theta.shape == (4, 5)
    b = km.bending_coordinates_from_configuration(c)
    np.testing.assert_array_equal(np.stack([theta * np.cos(phi), theta * np.sin(phi), dl, dphi], -1), b)
    assert float(configuration_parts(c[0, 0])[0]) == c[0, 0, 0]
    with pytest.raises(ValueError):
        configuration_parts(np.zeros(3))
