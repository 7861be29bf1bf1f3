"""Design object, presets, design files (JSON/TOML round trips) and their validation."""

import json
import math

import pytest

from cauto_opt.errors import InputError
from cauto_opt.model.design import (
    PRESETS,
    design_from_dict,
    design_from_file,
    design_to_dict,
    design_to_toml,
    load_design,
)


def test_preset_values_from_paper_table2(design):
    # paper Table 2: r = 34.0 mm, l_i in [120.0, 138.0] mm; ell = 129 mm and theta_max = 15 deg inferred (notes)
    assert design.tendon_radius_m == pytest.approx(0.034)
    assert (design.tendon_length_min_m, design.tendon_length_max_m) == pytest.approx((0.120, 0.138))
    assert design.backbone_length_m == pytest.approx(0.129)
    assert design.tendon_angles_deg == (0.0, 90.0, 180.0, 270.0)
    assert "assumed" in design.sources["bending_stiffness_Nm_per_rad"]
    assert "inferred" in design.sources["backbone_length_m"]


def test_every_field_has_a_source(design):
    d = design_to_dict(design)
    missing = [k for k in d if k not in ("name", "sources") and k not in design.sources]
    assert missing == []


def test_json_round_trip(design, tmp_path):
    p = tmp_path / "d.json"
    p.write_text(json.dumps(design_to_dict(design)))
    assert design_from_file(p) == design


def test_toml_round_trip(design, tmp_path):
    p = tmp_path / "d.toml"
    p.write_text(design_to_toml(design))
    back = design_from_file(p)
    assert back == design
    assert dict(back.sources) == dict(design.sources)


def test_preset_key_fills_missing(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text('preset = "larmbot"\nname = "wide"\ntendon_radius_m = 0.040\n')
    d = design_from_file(p)
    assert d.tendon_radius_m == 0.040 and d.backbone_length_m == PRESETS["larmbot"].backbone_length_m


def _bad(**changes):
    data = design_to_dict(PRESETS["larmbot"])
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("tendon_radius_m", -0.01, "> 0"),
        ("tendon_radius_m", 0.0, "> 0"),
        ("bending_stiffness_Nm_per_rad", float("nan"), "finite"),
        ("tension_min_N", 60.0, "tension_max_N"),
        ("tendon_length_min_m", 0.130, "backbone_length_m"),
        ("tendon_angles_deg", [0.0, 90.0, 180.0], None),
        ("tendon_angles_deg", [0.0, 10.0, 20.0, 30.0], "positively span"),
        ("tendon_angles_deg", [0.0, 0.0, 180.0, 270.0], "distinct"),
        ("tendon_radius_m", 1.0, "non-positive length"),
        ("servo_directions", [1, 1, 0, 1], "+1 or -1"),
        ("carried_mass_kg", -1.0, ">= 0"),
        ("servo_max_jerk_rad_s3", "fast", "number"),
        ("servo_directions", [1.5, 1, 1, 1], "+1 or -1"),
    ],
)
def test_invalid_values_are_refused_naming_key(key, value, needle):
    if key == "tendon_angles_deg" and len(value) == 3:
        # three tendons at 90 deg leave a 180 deg gap: cannot bend toward 270 deg
        data = _bad(tendon_angles_deg=value, servo_zero_offsets_deg=[90.0] * 3, servo_directions=[1] * 3)
        needle = "positively span"
    else:
        data = _bad(**{key: value})
    with pytest.raises(InputError) as e:
        design_from_dict(data)
    msg = str(e.value)
    assert needle in msg
    print(msg)


def test_unknown_key_refused():
    with pytest.raises(InputError, match="tendon_raduis_m"):
        design_from_dict(_bad(tendon_raduis_m=0.03))


def test_preset_must_be_a_name():
    with pytest.raises(InputError, match="preset"):
        design_from_dict({"preset": ["larmbot"]})


def test_missing_key_refused():
    data = design_to_dict(PRESETS["larmbot"])
    del data["axial_stiffness_N_per_m"]
    with pytest.raises(InputError, match="axial_stiffness_N_per_m.*missing"):
        design_from_dict(data)


def test_unknown_design_name():
    """Below the CLI the error names the parameter (``design``); the CLI shows it as ``--design``."""
    with pytest.raises(InputError, match="^design = 'no_such_design'") as exc:
        load_design("no_such_design")
    assert exc.value.field == "design"


def test_replace_validates(design):
    assert design.replace(tendon_radius_m=0.03).tendon_radius_m == 0.03
    with pytest.raises(InputError):
        design.replace(tension_max_N=math.inf)
