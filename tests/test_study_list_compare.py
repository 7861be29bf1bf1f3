"""``study list`` and ``study compare``: studies side by side from their stored summaries (no recomputation).

The summaries are written here by hand in the format the report builder stores, so the expected
table follows from them directly.
"""

import json

import pytest

from cauto_opt.cli.main import main


def _summary(tmp_path, name, best_value, metric_value, model_suffix="", metric="tension_limit_needed_N"):
    d = tmp_path / f"{name}{model_suffix}"
    d.mkdir()
    entry = {
        "values": {"tendon_radius_m": best_value},
        "metrics": {metric: metric_value, "workspace_area_m2": 1e-3},
        "metrics_display": {
            metric: {"value": metric_value, "display": metric_value, "unit": "N", "label": "tension limit"},
            "workspace_area_m2": {"value": 1e-3, "display": 1000.0, "unit": "mm^2", "label": "area"},
        },
    }
    summary = {"study": name, "method": "grid", "n_evaluations": 3, "n_feasible": 3, "best": entry, "baseline": entry,
               "provenance": {"report_built_utc": "2026-12-16T00:00:00+00:00"}}  # fmt: skip
    (d / "summary.json").write_text(json.dumps(summary))
    return d


def test_list_and_compare_two_models(tmp_path, capsys):
    _summary(tmp_path, "s", 0.03, 20.0, metric="peak_tension_N")  # stored before the metric was renamed
    _summary(tmp_path, "s", 0.03, 25.0, "__vertebrae-8")
    (tmp_path / "not_a_study").mkdir()
    assert main(["study", "list", "--results", str(tmp_path), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["studies"]
    assert [r["name"] for r in listed] == ["s", "s__vertebrae-8"]
    fig = tmp_path / "cmp.png"
    assert main(["study", "compare", "s", "s__vertebrae-8", "--results", str(tmp_path), "--out", str(fig), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # the former name is read as the current one: one row, A's value stored under the old name
    assert not [r for r in doc["metrics"] if r["metric"] == "peak_tension_N"]
    row = next(r for r in doc["metrics"] if r["design"] == "best" and r["metric"] == "tension_limit_needed_N")
    assert row["a"] == 20.0 and row["b"] == 25.0 and row["relative_difference"] == pytest.approx(0.25)
    assert row["label"] == "tension limit needed to hold the whole geometric workspace (worst load case)"
    area = next(r for r in doc["metrics"] if r["design"] == "best" and r["metric"] == "workspace_area_m2")
    assert area["unit"] == "mm^2" and area["relative_difference"] == 0.0
    assert fig.stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["study", "compare", "missing", "s"], "A = "),
        (["study", "compare", "s", "s", "--out", "x.pdf"], "--out"),
        (["study", "list", "--results", "no/such/dir"], "--results"),
    ],
)
def test_bad_compare_input_exits_2(tmp_path, capsys, monkeypatch, argv, needle):
    _summary(tmp_path, "s", 0.03, 20.0)
    monkeypatch.chdir(tmp_path)
    argv = [*argv, "--results", str(tmp_path)] if "--results" not in argv else argv
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
