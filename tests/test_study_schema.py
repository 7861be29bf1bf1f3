"""Study files: strict keys, bounds, metrics and methods are checked with errors naming the key."""

import math
import textwrap

import pytest

from cauto_opt.errors import InputError
from cauto_opt.study.methods import tasks_for
from cauto_opt.study.metrics import Metric
from cauto_opt.study.schema import Method, Sense, load_study, study_from_dict

GOOD = textwrap.dedent(
    """
    [study]
    name = "t"
    method = "grid"

    [base]
    preset = "larmbot"
    bending_angle_max_deg = 40.0

    [[variables]]
    field = "tendon_radius_m"
    lower = 0.02
    upper = 0.04
    points = 3

    [[objectives]]
    metric = "theta_all_directions_rad"
    """
)


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file_parses(tmp_path):
    s = load_study(_write(tmp_path, GOOD))
    assert s.name == "t" and s.method is Method.GRID
    assert s.base.bending_angle_max_deg == 40.0  # override applied to the preset
    assert s.base.tendon_radius_m == 0.034  # preset value kept
    assert s.variables[0].grid() == (0.02, 0.03, 0.04)
    assert s.objectives[0].metric is Metric.THETA_ALL_DIRECTIONS and s.objectives[0].sense is Sense.MAXIMIZE
    tasks = tasks_for(s)
    assert len(tasks) == 1 + 3  # baseline + grid
    assert len({t.key for t in tasks}) == len(tasks)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('metric = "theta_all_directions_rad"', 'metirc = "theta_all_directions_rad"', "objectives[0].metirc"),
        ("points = 3", "pionts = 3", "variables[0].pionts"),
        ('method = "grid"', 'methd = "grid"', "study.methd"),
        ("bending_angle_max_deg = 40.0", "bending_angle_max_dg = 40.0", "bending_angle_max_dg"),
        ('metric = "theta_all_directions_rad"', 'metric = "theta_all_direction_rad"', "objectives[0].metric"),
        ('method = "grid"', 'method = "gird"', "study.method"),
        ('field = "tendon_radius_m"', 'field = "tendon_radius"', "variables[0].field"),
    ],
)
def test_typo_is_refused_naming_the_key(tmp_path, old, new, field):
    assert old in GOOD
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace(old, new, 1)))
    assert e.value.field == field
    assert e.value.allowed  # says what is allowed


def test_unknown_key_lists_allowed_keys(tmp_path):
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace("points = 3", "points = 3\nstep = 0.01")))
    assert e.value.field == "variables[0].step"
    for k in ("field", "lower", "upper", "points"):
        assert k in e.value.allowed


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("upper = 0.04", "upper = 0.01", "variables[0].upper"),  # upper < lower
        ("upper = 0.04", "upper = 0.02", "variables[0].upper"),  # empty range
        ("lower = 0.02", "lower = -0.01", "variables[0].lower"),
        ("points = 3", "points = 0", "variables[0].points"),
        ("points = 3", "points = 2.5", "variables[0].points"),
        ("upper = 0.04", 'upper = "big"', "variables[0].upper"),
    ],
)
def test_bad_bounds_are_refused(tmp_path, old, new, field):
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace(old, new, 1)))
    assert e.value.field == field


def test_method_requirements(tmp_path):
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace('method = "grid"', 'method = "pareto"')))
    assert e.value.field == "study.method"  # Pareto needs two objectives
    text = GOOD + '\n[[objectives]]\nmetric = "tension_limit_needed_N"\nsense = "minimize"\n'
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, text))
    assert e.value.field == "load_cases"  # a wrench metric needs a load case
    grad = GOOD.replace('method = "grid"', 'method = "gradient"').replace(
        'metric = "theta_all_directions_rad"', 'metric = "workspace_area_m2"'
    )
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, grad))
    assert e.value.field == "objectives[0].metric"


def test_missing_tables_and_bad_names(tmp_path):
    with pytest.raises(InputError) as e:
        study_from_dict({"study": {"name": "x"}, "base": {"preset": "larmbot"}, "variables": []})
    assert e.value.field == "objectives"
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace('name = "t"', 'name = "../evil"')))
    assert e.value.field == "study.name"
    with pytest.raises(InputError) as e:
        load_study(_write(tmp_path, GOOD.replace("[study]", "[stduy]")))
    assert e.value.field == "study file.stduy"
    with pytest.raises(InputError):
        load_study(tmp_path / "missing.toml")
    with pytest.raises(InputError):
        load_study(_write(tmp_path, "[study\n", "broken.toml"))


def test_shipped_studies_parse():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "studies"
    files = sorted(root.glob("*.toml"))
    names = {p.stem for p in files}
    assert {"larmbot_paper", "radius_sweep", "optimise_radius_lengths"} <= names
    for p in files:
        s = load_study(p)
        assert s.name == p.stem
        assert len(tasks_for(s)) >= 2


def test_paper_study_tendon_range_matches_the_paper():
    """The shipped paper study's baseline reproduces Table 2's tendon range (120.0 .. 138.0 mm printed;
    129 +- 34 mm x 15 deg = 120.10 .. 137.90 mm, shared/notes/paper-notes.md) and Fig. 5's border."""
    from pathlib import Path

    from cauto_opt.study.extras import tendon_range, workspace_from_dict

    study = load_study(Path(__file__).resolve().parents[1] / "studies" / "larmbot_paper.toml")
    tr = tendon_range(study)
    lo, hi = tr["workspace"]["tendon_length_range_mm"]
    assert lo == pytest.approx(120.10, abs=0.005) and hi == pytest.approx(137.90, abs=0.005)
    assert tr["paper_tendon_range_mm"] == [120.0, 138.0]
    assert tr["workspace"]["reach_radius_mm"] == pytest.approx(16.79, abs=0.01)  # paper-notes: 16.79 mm at 15 deg
    ws = workspace_from_dict(tr["surface"])
    assert ws.positions.shape[-1] == 3 and ws.height_range_m[0] == pytest.approx(0.12753, abs=1e-5)
    for t in tr["per_tendon"]:  # servo angles: 90 deg +- (8.90 mm / 10 mm spool) rad
        assert t["servo_min_deg"] == pytest.approx(90.0 - math.degrees(0.00890 / 0.010), abs=0.01)
        assert t["servo_max_deg"] == pytest.approx(90.0 + math.degrees(0.00890 / 0.010), abs=0.01)


def test_cli_refuses_a_typo_with_exit_2_and_no_traceback(tmp_path, capsys):
    from cauto_opt.cli.main import main

    good = _write(tmp_path, GOOD, "good.toml")
    assert main(["study", "check", str(good)]) == 0
    bad = _write(tmp_path, GOOD.replace("lower = 0.02", "lowr = 0.02"), "bad.toml")
    capsys.readouterr()
    assert main(["study", "run", str(bad), "--results", str(tmp_path / "r"), "--progress", "never"]) == 2
    err = capsys.readouterr().err
    assert "variables[0].lowr" in err and "Traceback" not in err
    assert not (tmp_path / "r" / "t").exists()  # nothing was run


def test_former_metric_names_load_with_a_note_and_old_stores_resume(tmp_path, capsys):
    """``peak_tension_N`` and ``peak_servo_torque_Nm`` (what earlier versions called the tension limit
    and servo torque needed to hold the workspace) still load, as the renamed metrics, with a note;
    the definition hash is the one the earlier version computed for the file as written (so its
    stores resume, from the old file or the renamed one), and metrics stored under the former names
    are read under the current ones."""
    import hashlib
    import json
    import tomllib

    from cauto_opt.cli.main import main
    from cauto_opt.model.design import design_to_dict
    from cauto_opt.study.evaluate import DesignResult, Evaluation, Status, Task, TaskKind
    from cauto_opt.study.schema import DESCRIPTIVE_KEYS, metric_alias_notes
    from cauto_opt.study.storage import StudyStore

    old_text = GOOD + textwrap.dedent("""
        [[load_cases]]
        name = "up"

        [[objectives]]
        metric = "peak_tension_N"
        sense = "minimize"

        [[constraints]]
        metric = "peak_servo_torque_Nm"
        max = 1.0
        """)  # fmt: skip
    new_text = old_text.replace("peak_tension_N", "tension_limit_needed_N").replace("peak_servo_torque_Nm", "servo_torque_needed_Nm")
    old, new = load_study(_write(tmp_path, old_text, "old.toml")), load_study(_write(tmp_path, new_text, "new.toml"))
    assert old.objectives[1].metric is Metric.TENSION_LIMIT_NEEDED and old.constraints[0].metric is Metric.SERVO_TORQUE_NEEDED
    assert old.metrics_needed == new.metrics_needed and Metric("twin_slack_fraction") is Metric.TWIN_SLACK_FRACTION_MOVING
    notes = metric_alias_notes(old)
    assert len(notes) == 2 and notes[0].startswith("objectives[1].metric = 'peak_tension_N' is a former name, read as 'tension_limit_needed_N'")
    assert notes[1].startswith("constraints[0].metric = 'peak_servo_torque_Nm' is a former name, read as 'servo_torque_needed_Nm'")
    assert metric_alias_notes(new) == []
    # the earlier version's definition hash: the file's data as written, descriptive keys dropped, plus the base design
    data = tomllib.loads(old_text)
    data["study"] = {k: v for k, v in data["study"].items() if k not in DESCRIPTIVE_KEYS}
    base = {k: v for k, v in design_to_dict(old.base).items() if k not in ("sources", "name")}
    earlier = hashlib.sha256(json.dumps({"file": data, "base": base}, sort_keys=True, default=str).encode()).hexdigest()
    assert old.definition_hash == new.definition_hash == earlier
    db = tmp_path / "study.sqlite"
    with StudyStore(db) as st:  # a store of the earlier version: its hash, metrics under the former name
        st.bind_study(earlier, old_text, fresh=False)
        st.put(Evaluation(Task("k", 0, TaskKind.BASELINE, {}), {}, DesignResult(Status.OK, {"peak_tension_N": 20.0, "workspace_area_m2": 1e-3}), 0.1, "t"))
    with StudyStore(db) as st:
        st.bind_study(new.definition_hash, new_text, fresh=False, legacy_hash=new.source_hash)  # resumes: no InputError
        assert st.evaluations()[0].result.metrics == {"tension_limit_needed_N": 20.0, "workspace_area_m2": 1e-3}
    capsys.readouterr()
    assert main(["study", "check", str(tmp_path / "old.toml")]) == 0
    err = capsys.readouterr().err
    assert "note: objectives[1].metric = 'peak_tension_N' is a former name" in err and "write 'tension_limit_needed_N'" in err
