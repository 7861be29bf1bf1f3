"""Study variables given as a list of choices (``values = [...]``), e.g. the backbone model.

Reference for the metrics: the same geometric analysis called directly on the design with that
choice (an independent path through ``Design.replace`` instead of the study's task machinery).
"""

import hashlib
import json

import pytest

from cauto_opt.errors import InputError
from cauto_opt.model.design import load_design
from cauto_opt.study.evaluate import Status, TaskKind, evaluate_design, geometric_metrics
from cauto_opt.study.methods import task_key, tasks_for
from cauto_opt.study.schema import study_from_dict


def _study(variables, method="grid", **extra):
    data = {
        "study": {"name": "choices", "method": method},
        "base": {"preset": "larmbot", "vertebra_count": 4},
        "variables": variables,
        "objectives": [{"metric": "theta_all_directions_rad", "sense": "maximize"},
                       {"metric": "tendon_stroke_m", "sense": "minimize"}],
        "evaluation": {"n_theta": 5, "n_phi": 8},
    }
    data.update(extra)
    return study_from_dict(data)


def test_choices_make_the_grid_in_file_order_with_the_baseline_first():
    st = _study([{"field": "backbone_model", "values": ["vertebrae", "constant_curvature"]},
                 {"field": "tendon_radius_m", "lower": 0.026, "upper": 0.03, "points": 2}])
    v = st.variables[0]
    assert v.categorical and v.grid() == ("vertebrae", "constant_curvature") and v.points == 2
    tasks = tasks_for(st)
    assert tasks[0].kind is TaskKind.BASELINE and tasks[0].inputs["backbone_model"] == "constant_curvature"
    assert [t.inputs["backbone_model"] for t in tasks[1:]] == ["vertebrae"] * 2 + ["constant_curvature"] * 2
    assert len({t.key for t in tasks}) == len(tasks)


def test_numeric_task_keys_are_unchanged_so_old_stores_resume():
    inputs = {"tendon_radius_m": 0.03, "carried_mass_kg": 1}
    old = json.dumps(["sample", sorted((k, repr(float(v))) for k, v in inputs.items())])  # the formula before choices
    assert task_key(TaskKind.SAMPLE, inputs) == hashlib.sha256(old.encode()).hexdigest()[:20]


def test_a_choice_study_evaluates_each_model_like_a_direct_call():
    st = _study([{"field": "backbone_model", "values": ["constant_curvature", "vertebrae"]}])
    base = load_design("larmbot").replace(vertebra_count=4)
    for model in ("constant_curvature", "vertebrae"):
        res = evaluate_design(st, {"backbone_model": model})
        assert res.status is Status.OK, res.message
        direct, _ = geometric_metrics(base.replace(backbone_model=model), 5, 8)
        assert res.metrics == pytest.approx(direct, rel=1e-12), model
    cc = evaluate_design(st, {"backbone_model": "constant_curvature"}).metrics
    ch = evaluate_design(st, {"backbone_model": "vertebrae"}).metrics
    # the chain's tendons are straight chords, shorter than the arc's: the stroke differs
    assert cc["tendon_stroke_m"] != pytest.approx(ch["tendon_stroke_m"], rel=1e-9, abs=0)


@pytest.mark.parametrize(
    ("variable", "field", "allowed"),
    [
        ({"field": "backbone_model", "values": ["constant_curvature", "arc"]}, "variables[0].values[1]", "backbone_model"),
        ({"field": "backbone_model", "values": []}, "variables[0].values", "1 to"),
        ({"field": "backbone_model", "values": ["vertebrae", "vertebrae"]}, "variables[0].values", "at most once"),
        ({"field": "backbone_model", "values": ["vertebrae"], "lower": 0}, "variables[0].lower", "absent"),
        ({"field": "backbone_model", "values": [True]}, "variables[0].values[0]", "string or a finite number"),
        ({"field": "no_such_key", "values": [1]}, "variables[0].field", "design keys"),
        ({"field": "vertebra_count", "values": [4, 0]}, "variables[0].values[1]", "vertebra_count"),
    ],
)
def test_bad_choices_are_refused_naming_the_entry(variable, field, allowed):
    with pytest.raises(InputError) as e:
        _study([variable])
    assert e.value.field == field and allowed in str(e.value), str(e.value)


def test_gradient_method_refuses_a_choice_variable():
    with pytest.raises(InputError, match="grid or pareto") as e:
        _study([{"field": "tendon_radius_m", "values": [0.026, 0.03]}], method="gradient")
    assert e.value.field == "study.method"


def test_a_worker_without_a_metric_provider_fails_the_design_and_missing_metrics_rank_last(monkeypatch):
    import cauto_opt.study.evaluate as evaluate_module
    from cauto_opt.study.evaluate import DesignResult, Evaluation, Task
    from cauto_opt.study.methods import scores
    from cauto_opt.study.metrics import Provider

    st = _study([{"field": "tendon_radius_m", "lower": 0.026, "upper": 0.03, "points": 2}])
    monkeypatch.setattr(evaluate_module, "provider_available", lambda p: p is not Provider.GEOMETRIC)
    res = evaluate_design(st, {"tendon_radius_m": 0.03})
    assert res.status is Status.FAILED and "geometric metrics unavailable on worker" in res.message
    # a stored evaluation without its objective's metric ranks below any with it, whatever the sense
    task = Task("k", 1, TaskKind.SAMPLE, {"tendon_radius_m": 0.03})
    empty = Evaluation(task, {"tendon_radius_m": 0.03}, DesignResult(Status.OK, {}, {}), 0.0, "w")
    full = Evaluation(task, {"tendon_radius_m": 0.03},
                      DesignResult(Status.OK, {"theta_all_directions_rad": 0.1, "tendon_stroke_m": 1e3}, {}), 0.0, "w")
    assert scores(st, empty) == (float("-inf"), float("-inf"))
    assert scores(st, full) > scores(st, empty)
