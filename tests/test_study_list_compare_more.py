"""``study list`` and ``study compare`` of studies run with ``--no-report`` (read from their store,
study.sqlite) and of studies whose base designs differ.

References: the report builder (``cauto-opt study report``) writes summary.json from the same store
by its own code; what list and compare read from a store must be what they read from that summary.
The gains over the baseline are the report's own ``gain_over_baseline``. The studies are tiny (a
3-point grid of the geometric workspace, 9 x 36 poses) so that each runs in a few seconds.
"""

from __future__ import annotations

import json
import shutil

import pytest

from cauto_opt.cli.main import main
from cauto_opt.model.design import load_design

STUDY = """
[study]
name = "{name}"
method = "grid"

[base]
preset = "larmbot"
bending_angle_max_deg = {bend}
{extra}
[[variables]]
field = "tendon_radius_m"
lower = 0.020
upper = 0.045
points = 3

[[objectives]]
metric = "theta_all_directions_rad"

[evaluation]
n_theta = 9
n_phi = 36
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """results/: ``plain`` (run with --no-report), ``plain_built`` (a copy of it, report built) and
    ``other`` (a different base: bending limit 30 deg and 0.5 kg carried; report built)."""
    root = tmp_path_factory.mktemp("studies")
    res = root / "results"
    for name, bend, extra, report in (("plain", 40.0, "", False), ("other", 30.0, "carried_mass_kg = 0.5\n", True)):
        f = root / f"{name}.toml"
        f.write_text(STUDY.format(name=name, bend=bend, extra=extra))
        argv = ["study", "run", str(f), "--results", str(res), "--workers", "1", "--progress", "never", "--json"]
        assert main(argv + ([] if report else ["--no-report"])) == 0
    assert not (res / "plain" / "summary.json").exists() and (res / "plain" / "study.sqlite").is_file()
    shutil.copytree(res / "plain", res / "plain_built")
    assert main(["study", "report", str(res / "plain_built"), "--json"]) == 0
    assert (res / "plain_built" / "summary.json").is_file()
    return res


def _json(argv, capsys):
    capsys.readouterr()
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _summary(path):
    return json.loads((path / "summary.json").read_text(encoding="utf-8"))


def test_list_shows_a_study_run_without_report_as_its_report_would(results, capsys):
    rows = {r["name"]: r for r in _json(["study", "list", "--results", str(results)], capsys)["studies"]}
    assert set(rows) == {"plain", "plain_built", "other"}
    plain, built = rows["plain"], rows["plain_built"]
    assert plain["report"] is False and built["report"] is True
    for key in ("study", "method", "designs", "feasible", "best"):
        assert plain[key] == built[key], key  # read from the store = what the report builder wrote
    assert plain["designs"] == 4 and plain["best"] == _summary(results / "plain_built")["best"]["values"]
    assert plain["date_utc"]  # the last run's
    text = main(["study", "list", "--results", str(results)]), capsys.readouterr().out
    assert text[0] == 0
    line = next(ln for ln in text[1].splitlines() if ln.startswith("plain "))
    assert "no report" in line and "4 designs" in line
    assert "no report" not in next(ln for ln in text[1].splitlines() if ln.startswith("plain_built"))


def test_compare_reads_a_study_without_report_from_its_store(results, capsys):
    doc = _json(["study", "compare", "plain", "plain_built", "--results", str(results)], capsys)
    assert doc["a"]["report"] is False and doc["b"]["report"] is True
    assert doc["base_differences"] == [] and doc["gains"] == "B relative to A"
    best = [r for r in doc["metrics"] if r["design"] == "best"]
    assert best and all(r["a"] == r["b"] for r in doc["metrics"])  # the same study, two ways of reading it
    assert all(r["relative_difference"] in (0.0, None) for r in doc["metrics"])
    gain = _summary(results / "plain_built")["gain_over_baseline"]["theta_all_directions_rad"]["relative"]
    row = next(r for r in best if r["metric"] == "theta_all_directions_rad")
    assert row["gain_a"] == pytest.approx(gain, rel=1e-12) and row["gain_b"] == pytest.approx(gain, rel=1e-12)
    capsys.readouterr()
    assert main(["study", "compare", "plain", "plain_built", "--results", str(results)]) == 0
    assert "base designs: the same" in capsys.readouterr().out


def test_compare_names_the_base_fields_that_differ_and_uses_each_own_baseline(results, capsys, tmp_path):
    fig = tmp_path / "cmp.svg"
    doc = _json(["study", "compare", "plain", "other", "--results", str(results), "--out", str(fig)], capsys)
    larmbot = load_design("larmbot")
    assert doc["base_differences"] == [
        {"field": "bending_angle_max_deg", "a": 40.0, "b": 30.0, "unit": "deg"},
        {"field": "carried_mass_kg", "a": larmbot.carried_mass_kg, "b": 0.5, "unit": "kg"},
    ]
    assert "own baseline" in doc["gains"]
    row = next(r for r in doc["metrics"] if r["design"] == "best" and r["metric"] == "theta_all_directions_rad")
    # each against its own baseline: the report builder's gains of each study (A's from its built copy)
    gain_a = _summary(results / "plain_built")["gain_over_baseline"]["theta_all_directions_rad"]["relative"]
    gain_b = _summary(results / "other")["gain_over_baseline"]["theta_all_directions_rad"]["relative"]
    assert row["gain_a"] == pytest.approx(gain_a, rel=1e-12) and row["gain_b"] == pytest.approx(gain_b, rel=1e-12)
    # the figure draws two bars (A's gain, B's gain) per metric that has one
    rows = [r for r in doc["metrics"] if r["design"] == "best" and (r["gain_a"] is not None or r["gain_b"] is not None)]
    assert fig.read_text(encoding="utf-8").count('id="patch_') >= 2 * len(rows) + 2
    capsys.readouterr()
    assert main(["study", "compare", "plain", "other", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "base designs differ in 2 field(s)" in out
    line = next(ln for ln in out.splitlines() if "bending_angle_max_deg" in ln)
    assert "A: 40" in line and "B: 30" in line and line.rstrip().endswith("deg")
    assert "own baseline" in out
    theta = next(ln for ln in out.splitlines() if ln.startswith("best") and "largest bending angle in every direction" in ln)
    assert f"{100 * gain_a:+.2f} %" in theta and f"{100 * gain_b:+.2f} %" in theta


def test_a_damaged_store_is_not_listed_and_compare_names_it(results, capsys, tmp_path):
    root = tmp_path / "r"
    shutil.copytree(results / "plain", root / "plain")
    (root / "broken").mkdir()
    (root / "broken" / "study.sqlite").write_bytes(b"not a database" * 100)
    assert [r["name"] for r in _json(["study", "list", "--results", str(root)], capsys)["studies"]] == ["plain"]
    capsys.readouterr()
    assert main(["study", "compare", "broken", "plain", "--results", str(root)]) == 2
    err = capsys.readouterr().err
    assert "A = " in err and "study.sqlite" in err and "Traceback" not in err
