"""What a load means and which loads are accepted, the same on every command.

``--payload-kg 0`` removes the carried mass only (the vertebra disks keep their weight);
``--no-gravity`` (library: ``Load.from_design(..., gravity=False)``, ``LoadCase(gravity=False)``)
removes every weight. One rule, in the library, refuses a load the model cannot represent: a force
of at least the axial stiffness times the backbone length (it would compress the backbone to zero
length); statics, ik, feasible and map give the same refusal.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cauto_opt.analysis.wrench.feasibility import wrench_feasibility
from cauto_opt.analysis.wrench.problem import LoadCase
from cauto_opt.cli.main import build_parser, main
from cauto_opt.errors import InputError
from cauto_opt.model.design import STANDARD_GRAVITY_M_S2
from cauto_opt.model.statics import Load, forward_statics

COMMANDS = ("statics", "ik", "feasible", "map")


def _argv(command: str, tmp_path) -> list[str]:
    """A valid request of each command (a coarse map)."""
    return {
        "statics": ["statics", "--tensions", "1,1,1,1"],
        "ik": ["ik", "--theta", "5", "--phi", "30"],
        "feasible": ["feasible", "--theta", "5", "--phi", "30"],
        "map": ["map", "--out", str(tmp_path / "m"), "--no-plots", "--theta-step", "5", "--phi-step", "90"],
    }[command]


def _run(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _json(capsys, argv):
    code, out, err = _run(capsys, [*argv, "--json"])
    assert code == 0, err
    return json.loads(out)


def _gravity_doc(command: str, doc: dict) -> dict:
    """Where each command echoes the gravity loads it applied."""
    if command == "feasible":
        return doc["load"]["gravity"]
    if command == "map":
        (g,) = doc["gravity"]  # one load case
        return g
    return doc["gravity"]


# -- what --payload-kg 0 means, and the weightless case ---------------------------------------------


def test_zero_payload_keeps_the_disk_weight_first_order(preset):
    """Equal tensions on a base tilted 10 deg about x0, no carried mass: the disks alone bend the
    backbone. To first order about the straight arc (constant curvature), disk k sits at arc
    fraction s_k = k / N and moves sideways by s_k^2 L theta / 2, so the weights' generalised force
    is m_v g sin(10 deg) (L / 2) sum_k s_k^2 and theta ~ that / k_b (virtual work; the equal
    tensions add no moment). ``gravity=False`` leaves it straight (nothing bends it)."""
    assert preset.backbone_model == "constant_curvature"
    tilt = (math.radians(10.0), 0.0)
    tensions = np.ones(4)
    with_disks = forward_statics(preset, tensions, Load.from_design(preset, 0.0, tilt))
    weightless = forward_statics(preset, tensions, Load.from_design(preset, 0.0, tilt, gravity=False))
    n, length = preset.vertebra_count, preset.backbone_length_m
    moment = preset.vertebra_mass_kg * STANDARD_GRAVITY_M_S2 * math.sin(tilt[0]) * length / 2 * sum((k / n) ** 2 for k in range(1, n + 1))
    assert with_disks.configuration[0] == pytest.approx(moment / preset.bending_stiffness_Nm_per_rad, rel=0.02)
    assert with_disks.configuration[0] > 1e-3
    assert abs(weightless.configuration[0]) < 1e-12
    assert not Load.from_design(preset, 0.8, tilt, gravity=False).gravity
    assert Load.from_design(preset, 0.0, tilt).gravity


def test_gravity_loads_echoed_by_the_library(preset):
    g = Load.from_design(preset, 0.5).gravity_loads(preset)
    assert g["gravity"] is True
    assert g["carried_mass_kg"] == 0.5
    assert g["carried_weight_N"] == pytest.approx(0.5 * STANDARD_GRAVITY_M_S2, rel=1e-15)
    assert g["disk_weight_N"] == pytest.approx(preset.vertebra_count * preset.vertebra_mass_kg * STANDARD_GRAVITY_M_S2, rel=1e-15)
    off = Load.from_design(preset, 0.5, gravity=False).gravity_loads(preset)
    assert off["gravity"] is False and off["carried_weight_N"] == 0.0 and off["disk_weight_N"] == 0.0
    assert off["carried_mass_kg"] == 0.5  # the mass is still there; it weighs nothing


@pytest.mark.parametrize("command", COMMANDS)
def test_no_gravity_option_on_every_load_command(command, capsys, tmp_path, preset):
    """``--no-gravity``: the carried mass weighs nothing, so 0.8 kg and 0 kg give the same answer;
    the output says which gravity loads were applied."""
    base = _argv(command, tmp_path)
    heavy = _json(capsys, [*base, "--no-gravity", "--payload-kg", "0.8"])
    light = _json(capsys, [*base, "--no-gravity", "--payload-kg", "0"])
    on = _json(capsys, [*base, "--payload-kg", "0"])
    for doc in (heavy, light):
        g = _gravity_doc(command, doc)
        assert g["gravity"] is False and g["carried_weight_N"] == 0.0 and g["disk_weight_N"] == 0.0
    g_on = _gravity_doc(command, on)
    assert g_on["gravity"] is True and g_on["carried_weight_N"] == 0.0
    assert g_on["disk_weight_N"] == pytest.approx(preset.vertebra_count * preset.vertebra_mass_kg * STANDARD_GRAVITY_M_S2)
    key = {"statics": "configuration", "ik": "tensions_N", "feasible": "tensions_N", "map": "feasible_fraction"}[command]
    assert heavy[key] == light[key]
    if command in ("ik", "feasible"):  # the disks' weight needs tension: gravity on differs
        assert not np.allclose(light[key], on[key], rtol=0, atol=1e-9)


def test_no_gravity_text_output_says_so(capsys):
    code, out, _ = _run(capsys, ["statics", "--tensions", "1,1,1,1", "--no-gravity"])
    assert code == 0
    (line,) = [x for x in out.splitlines() if x.startswith("gravity")]
    assert "off" in line
    code, out, _ = _run(capsys, ["statics", "--tensions", "1,1,1,1", "--payload-kg", "0"])
    (line,) = [x for x in out.splitlines() if x.startswith("gravity")]
    assert "disks" in line and "on" in line


@pytest.mark.parametrize("command", COMMANDS)
def test_help_says_what_zero_payload_means(command):
    sub = build_parser()._subparsers._group_actions[0].choices[command]
    helps = {a.dest: a.help for a in sub._actions}
    assert "disks" in helps["payload_kg"] and "--no-gravity" in helps["payload_kg"]
    assert "disks" in helps["no_gravity"]


# -- one rule for the loads the model represents ----------------------------------------------------

#: 10^4 kg weighs 98 kN, far beyond k_c L (larmbot: 50 kN/m x 0.129 m = 6450 N).
TOO_HEAVY_KG = "10000"


@pytest.mark.parametrize("command", COMMANDS)
def test_too_heavy_payload_same_refusal_everywhere(command, capsys, tmp_path, preset):
    """Exit 2 and one line: the library's own message, the option named as on the command line."""
    with pytest.raises(InputError) as library:
        Load.from_design(preset, float(TOO_HEAVY_KG)).check_representable(preset)
    code, _out, err = _run(capsys, [*_argv(command, tmp_path), "--payload-kg", TOO_HEAVY_KG])
    assert code == 2, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0] == f"cauto-opt {command}: error: --payload-kg = 10000.0 is invalid; allowed: {library.value.allowed}"
    assert "total force below 6450 N" in lines[0] and "657.7 kg" in lines[0]  # k_c L = 6450 N = 657.7 kg x 9.80665 m/s^2


def test_too_heavy_payload_weighs_nothing_without_gravity(capsys, tmp_path):
    code, _out, err = _run(capsys, [*_argv("statics", tmp_path), "--payload-kg", TOO_HEAVY_KG, "--no-gravity"])
    assert code == 0, err


def test_library_refuses_the_same_load(preset):
    """The bound is k_c L (closed form); just below it the load is accepted, above refused, by the
    model's Load and by the wrench analysis' LoadCase alike, with the same message."""
    f_max = preset.axial_stiffness_N_per_m * preset.backbone_length_m
    m_max = f_max / STANDARD_GRAVITY_M_S2
    Load.from_design(preset, 0.999 * m_max).check_representable(preset)
    LoadCase(payload_kg=0.999 * m_max).check_representable(preset)
    with pytest.raises(InputError) as model_err:
        Load.from_design(preset, 1e4).check_representable(preset)
    with pytest.raises(InputError) as case_err:
        wrench_feasibility(preset, 0.1, 0.0, LoadCase(payload_kg=1e4))
    assert model_err.value.field == case_err.value.field == "payload_kg"
    assert str(model_err.value) == str(case_err.value)
    assert f"{f_max:.4g} N" in model_err.value.allowed
    with pytest.raises(InputError, match="wrench"):
        LoadCase(wrench_box=(2 * f_max, 0, 0, 0, 0, 0)).check_representable(preset)
    with pytest.raises(InputError, match="wrench"):
        Load.from_design(preset, 0.0, wrench=(0, 0, -2 * f_max, 0, 0, 0)).check_representable(preset)
    LoadCase(payload_kg=1e4, gravity=False).check_representable(preset)  # weightless: nothing to carry


def test_no_gravity_with_an_imu_target_is_refused(capsys):
    """An IMU target is a direction of gravity in {S}: without gravity the request has no meaning."""
    code, _out, err = _run(capsys, ["ik", "--imu-deg", "5,0", "--no-gravity"])
    assert code == 2 and err.startswith("cauto-opt ik: error: --no-gravity = True is invalid") and "--imu-deg" in err
