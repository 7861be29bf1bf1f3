"""A stored tension-feasibility map keeps what stops each pose (the report shows it on hover)."""

from __future__ import annotations

import json

import numpy as np

from cauto_opt.model.design import PRESETS
from cauto_opt.study.extras import wrench_workspace_from_dict, wrench_workspace_to_dict
from cauto_opt.study.schema import study_from_dict
from cauto_opt.study.wrench_metrics import wrench_workspace

STUDY = study_from_dict({
    "study": {"name": "w", "method": "grid"}, "base": {"preset": "larmbot"},
    "variables": [{"field": "tendon_radius_m", "lower": 0.03, "upper": 0.034, "points": 2}],
    "load_cases": [{"name": "carried", "payload_kg": 0.8, "wrench_box": [2, 2, 2, 0.2, 0.2, 0.1]}],
    "objectives": [{"metric": "wrench_theta_all_directions_rad"}],
})  # fmt: skip


def test_per_pose_binding_survives_the_store():
    ws = wrench_workspace(PRESETS["larmbot"], STUDY.load_cases, 7, 12)
    assert ws.map.binding is not None
    data = json.loads(json.dumps(wrench_workspace_to_dict(ws)))  # as the SQLite artifact holds it
    back = wrench_workspace_from_dict(data, STUDY)
    assert back.map.binding.shape == np.asarray(ws.map.binding).shape
    assert (back.map.binding == np.asarray(ws.map.binding).astype(str)).all()
    assert np.array_equal(back.map.tension_margin_N, ws.map.tension_margin_N, equal_nan=True)


def test_a_map_stored_without_binding_still_loads():
    ws = wrench_workspace(PRESETS["larmbot"], STUDY.load_cases, 7, 12)
    data = json.loads(json.dumps(wrench_workspace_to_dict(ws)))
    del data["map"]["binding"]  # a store written before the labels were kept
    assert wrench_workspace_from_dict(data, STUDY).map.binding is None
