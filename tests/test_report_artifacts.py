"""Typed artifacts between the study's extras and the report: stores written before the types load,
round-trip to the same JSON, and a misspelt field fails where it is written or read.

Reference: ``tests/data/artifacts_untyped_store.json``, the artifacts of a tiny study exactly as
the untyped writers stored them (its ``note`` says what was cut to keep it small).
"""

import copy
import dataclasses
import json
import math
import textwrap
from pathlib import Path

import pytest

from cauto_opt.errors import InputError
from cauto_opt.study.artifacts import (
    CalibrationComparison,
    ExperimentTrajectory,
    ReplaySummary,
    ShapedTrajectories,
    TendonRange,
    TendonSpan,
    TwinReplay,
    UncertaintyBox,
    WorkspaceSummary,
    WrenchMapArtifact,
    from_json,
    to_json,
)

OLD = json.loads((Path(__file__).parent / "data" / "artifacts_untyped_store.json").read_text())["artifacts"]

STUDY = """
[study]
name = "old_store"
method = "grid"

[base]
preset = "larmbot"

[[variables]]
field = "tendon_radius_m"
lower = 0.02
upper = 0.03
points = 2

[[load_cases]]
name = "upright"

[[objectives]]
metric = "wrench_theta_all_directions_rad"

[evaluation]
n_theta = 3
n_phi = 4

[report]
extras = ["tendon_range"]
"""


def _layout(x):
    """The nesting of keys of a JSON value (lists by their first item), without the values."""
    if isinstance(x, dict):
        return {k: _layout(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_layout(x[0])] if x else []
    return type(x).__name__ if not isinstance(x, (int, float)) or isinstance(x, bool) else "number"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from cauto_opt.study.schema import load_study

    f = tmp_path_factory.mktemp("art") / "old_store.toml"
    f.write_text(textwrap.dedent(STUDY))
    return load_study(f)


KINDS = [("tendon_range", TendonRange), ("wrench_map_baseline", WrenchMapArtifact), ("wrench_map_best", WrenchMapArtifact),
         ("experiment_trajectory", ExperimentTrajectory), ("twin", TwinReplay), ("shaped_trajectories", ShapedTrajectories),
         ("calibration", CalibrationComparison), ("uncertainty", UncertaintyBox)]  # fmt: skip


@pytest.mark.parametrize("name,kind", KINDS)
def test_an_untyped_store_loads_and_round_trips_to_the_same_json(name, kind):
    typed = kind.stored(OLD, name)
    assert isinstance(typed, kind)
    assert typed.to_json() == OLD[name]  # nothing lost, nothing renamed: the store's JSON is unchanged
    assert json.loads(json.dumps(typed.to_json())) == OLD[name]


def test_the_typed_fields_hold_the_stored_values():
    tr = TendonRange.stored(OLD)
    raw = OLD["tendon_range"]
    assert tr.paper_tendon_range_mm == (120.0, 138.0)  # paper Table 2
    assert tr.workspace.tendon_length_range_mm == tuple(raw["workspace"]["tendon_length_range_mm"])
    assert [t.tendon for t in tr.per_tendon] == [1, 2, 3, 4]
    assert tr.per_tendon[2].length_max_mm == raw["per_tendon"][2]["length_max_mm"]
    maps = WrenchMapArtifact.by_role(OLD)
    assert set(maps) == {"baseline", "best"}
    assert maps["best"].workspace.map.binding == OLD["wrench_map_best"]["workspace"]["map"]["binding"]
    assert maps["baseline"].values == OLD["wrench_map_baseline"]["values"]


@pytest.mark.parametrize("name,kind", [k for k in KINDS if k[1] is not WrenchMapArtifact])
def test_the_writer_check_names_a_misspelt_key(name, kind):
    """A writer's JSON is checked as its kind: a key no field names fails, naming the key."""
    with pytest.raises(TypeError, match="'desing'"):
        kind.checked({**OLD[name], "desing": "x"})
    assert kind.checked(OLD[name]).to_json() == OLD[name]


def test_open_records_keep_the_keys_they_do_not_name():
    """The twin's replay summary is written by the twin package: the keys the report does not
    show are kept as they were (``more``) and written back."""
    tw = TwinReplay.stored(OLD)
    raw = OLD["twin"]["summary"]
    assert tw.summary.command_duration_s == raw["command_duration_s"]
    named = {f.name for f in dataclasses.fields(ReplaySummary)}
    assert tw.summary.more and tw.summary.more == {k: v for k, v in raw.items() if k not in named}
    assert to_json(tw.summary) == raw


def test_stores_from_before_the_optional_fields_load():
    """Stores older still had no surface in ``tendon_range`` and no per-pose ``binding`` in the maps."""
    old = copy.deepcopy(OLD)
    del old["tendon_range"]["surface"]
    del old["wrench_map_best"]["workspace"]["map"]["binding"]
    tr = TendonRange.stored(old)
    m = WrenchMapArtifact.stored(old, "wrench_map_best")
    assert tr.surface is None and m.workspace.map.binding is None
    assert tr.to_json() == old["tendon_range"] and m.to_json() == old["wrench_map_best"]


def test_a_missing_required_field_names_it():
    bad = copy.deepcopy(OLD["tendon_range"])
    del bad["per_tendon"]
    with pytest.raises(InputError, match=r"TendonRange\.per_tendon"):
        TendonRange.from_json(bad)


def test_a_misspelt_field_fails_at_the_writer_and_at_the_reader():
    with pytest.raises(TypeError, match="lenght_max_mm"):
        TendonSpan(tendon=1, length_min_mm=120.0, lenght_max_mm=138.0, servo_min_deg=0.0, servo_max_deg=1.0)
    with pytest.raises(TypeError, match="reach_mm"):  # a metric the stored summary does not know
        WorkspaceSummary.of({**OLD["tendon_range"]["workspace"], "reach_mm": 1.0})
    with pytest.raises(AttributeError):
        _ = TendonRange.stored(OLD).workspace.theta_max_degrees


def test_the_writers_store_the_layout_of_the_untyped_store(study):
    """Today's writers (tendon_range, the wrench maps) produce the keys, nesting and kinds of the
    reference store, so a store written now reads like one written before."""
    from cauto_opt.study.extras import tendon_range, wrench_workspace_from_dict, wrench_workspace_to_dict

    assert _layout(tendon_range(study)) == _layout(OLD["tendon_range"])
    ws = wrench_workspace_from_dict(OLD["wrench_map_best"]["workspace"], study)
    assert wrench_workspace_to_dict(ws) == OLD["wrench_map_best"]["workspace"]  # rebuilt, written again: the same


def test_generic_conversion_follows_nested_annotations():
    """from_json/to_json on a hand-made nested value: ints for floats become floats, tuples stay
    tuples, lists of records become records (the conversion the artifact kinds rely on)."""
    tr = from_json(TendonRange, {"design": "d", "workspace": {"theta_max_deg": 15, "empty": False},
                                 "per_tendon": [{"tendon": 1, "length_min_mm": 120, "length_max_mm": 138.5,
                                                 "servo_min_deg": -1, "servo_max_deg": 2}],
                                 "paper_tendon_range_mm": [120, 138], "paper_source": "s", "unknown": 1})  # fmt: skip
    assert tr.workspace.theta_max_deg == 15.0 and isinstance(tr.workspace.theta_max_deg, float)
    assert tr.per_tendon == (TendonSpan(1, 120.0, 138.5, -1.0, 2.0),)
    assert tr.paper_tendon_range_mm == (120.0, 138.0) and tr.surface is None
    assert to_json(tr.per_tendon[0]) == {"tendon": 1, "length_min_mm": 120.0, "length_max_mm": 138.5,
                                         "servo_min_deg": -1.0, "servo_max_deg": 2.0}  # fmt: skip
    assert math.isclose(tr.workspace.theta_max_deg, 15.0)


def test_the_twin_sections_read_an_untyped_store():
    """The twin, shaped-trajectory and calibration sections from the reference store."""
    from cauto_opt.report.twin_sections import sections_html

    html = sections_html(OLD, {}, lambda c, p: "")
    tw, sh = OLD["twin"], OLD["shaped_trajectories"]
    assert "Digital twin: the experiment path in MuJoCo" in html and f"N = {tw['vertebrae']} vertebrae" in html
    assert tw["modes"]["modes"][0]["kind"] in html and "First modes of the twin" in html
    assert f"{tw['error_maps']['summary']['held_points']} of {tw['error_maps']['summary']['points']} points" in html
    assert "Shaped trajectories in the twin" in html and sh["shaper"]["kind"] in html
    assert OLD["calibration"]["note"].split(":")[0] in html


def test_the_report_sections_read_an_untyped_store(study, tmp_path):
    """The report's extras section and figures drawn from the reference store (no recomputation)."""
    from cauto_opt.report.extra_figures import extra_figure_steps, extras_html
    from cauto_opt.study.methods import analyse

    html = extras_html(OLD)
    lo, hi = OLD["tendon_range"]["workspace"]["tendon_length_range_mm"]
    assert f"{lo:.2f} .. {hi:.2f}" in html and "120.0 .. 138.0" in html
    assert "Experiment trajectory (paper section 3.2)" in html and OLD["experiment_trajectory"]["command"] in html
    steps = dict(extra_figure_steps(study, analyse(study, []), OLD, tmp_path))
    assert set(steps) == {"workspace (Fig. 5)", "wrench maps", "experiment trajectory"}
    for draw in steps.values():
        for _, png in draw():
            assert png.is_file() and png.stat().st_size > 0
