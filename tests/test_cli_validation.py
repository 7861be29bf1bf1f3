"""Values are checked once, in the library; the CLI names the option the user typed.

Each command case gives one bad value that only the library checks now (the CLI's own copy of the
check is gone) and asserts what a user must see: exit status 2, one line on stderr naming the
option as typed (``--speed-fraction``, not the library's ``speed_fraction``), the value and what
is allowed, and no traceback. The reference for "what is allowed" is the library's own bound
(imported, not retyped), so a test fails if the CLI stops translating or the library stops checking.
"""

from __future__ import annotations

import argparse

import pytest

from cauto_opt.cli.main import _as_option, _options_of, build_parser, main, option_of_field
from cauto_opt.errors import InputError
from cauto_opt.model.design import PAYLOAD_KG_MAX


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as e:  # argparse errors
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code: int, err: str, *needles: str) -> str:
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# --------------------------------------------------------------------------------------------------
# The translation: library field -> option, from the argparse definitions


def _parsed(argv: list[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    parser = build_parser()
    return parser, parser.parse_args(argv)


def test_options_come_from_the_subcommand_definitions() -> None:
    parser, args = _parsed(["trajectory", "--path", "experiment"])
    options = _options_of(parser, args)
    assert options["speed_fraction"] == "--speed-fraction"
    assert options["pretension_n"] == "--pretension-n"
    assert options["design"] == "--design"
    assert "tensions" not in options  # an option of statics, not of trajectory


def test_nested_subcommand_options_are_found() -> None:
    parser, args = _parsed(["twin", "statics", "--tensions", "1,1,1,1"])
    assert _options_of(parser, args)["tensions"] == "--tensions"


@pytest.mark.parametrize(
    ("field", "option"),
    [
        ("speed_fraction", "--speed-fraction"),  # dest equal to the parameter name
        ("pretension_N", "--pretension-n"),  # the same name in another case
        ("rate_hz", "--rate"),  # the explicit table
        ("waypoint_tol_deg", "--waypoint-tol-deg"),
        ("mode_hz", "--mode-hz"),
    ],
)
def test_field_to_option(field: str, option: str) -> None:
    parser, args = _parsed(["trajectory", "--path", "experiment"])
    assert option_of_field(field, _options_of(parser, args)) == option


def test_indexed_field_keeps_its_index() -> None:
    parser, args = _parsed(["statics", "--tensions", "1,1,1,1"])
    assert option_of_field("tensions[2]", _options_of(parser, args)) == "--tensions[2]"


def test_fields_without_an_option_or_from_a_file_are_left_alone() -> None:
    parser, args = _parsed(["trajectory", "--path", "experiment"])
    options = _options_of(parser, args)
    assert option_of_field("tensions", options) is None
    assert option_of_field("study.name", options) is None  # a file's dotted key
    e = InputError("speed_fraction", 2.0, "a fraction", source="plan.toml")
    assert _as_option(e, args, parser) is e  # a key of that file, not the option
    e = InputError("--rate", 0.0, "a rate")
    assert _as_option(e, args, parser) is e


# --------------------------------------------------------------------------------------------------
# Commands: one bad value each, checked by the library only


def test_trajectory_speed_fraction(capsys: pytest.CaptureFixture[str]) -> None:
    from cauto_opt.analysis.trajectory.planning import SPEED_FRACTION_MIN

    code, _out, err = run_cli(["trajectory", "--path", "experiment", "--speed-fraction", "1.5"], capsys)
    line = assert_refused(code, err, "--speed-fraction", "1.5", f"[{SPEED_FRACTION_MIN:g}, 1]")
    assert "speed_fraction" not in line


def test_trajectory_rate(capsys: pytest.CaptureFixture[str]) -> None:
    from cauto_opt.analysis.trajectory.planning import RATE_RANGE_HZ

    code, _out, err = run_cli(["trajectory", "--path", "experiment", "--rate", "0.5"], capsys)
    line = assert_refused(code, err, "--rate", "0.5", f"[{RATE_RANGE_HZ[0]:g}, {RATE_RANGE_HZ[1]:g}] Hz")
    assert "rate_hz" not in line


def test_trajectory_mode_hz(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run_cli(["trajectory", "--path", "experiment", "--mode-hz", "-3"], capsys)
    assert_refused(code, err, "--mode-hz", "-3", "> 0 Hz")


def test_trajectory_pretension(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run_cli(["trajectory", "--path", "experiment", "--pretension-n", "-1"], capsys)
    line = assert_refused(code, err, "--pretension-n", "-1", "> 0 N")
    assert "pretension_N" not in line


def test_trajectory_payload(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run_cli(["trajectory", "--path", "experiment", "--payload-kg", "-2"], capsys)
    assert_refused(code, err, "--payload-kg", "-2", f"[0, {PAYLOAD_KG_MAX:g}] kg")


def test_library_speed_fraction_bound_is_the_clis() -> None:
    """The library refuses what the CLI refused before (a plan below 0.001 of the limits lasts too long)."""
    from cauto_opt.analysis.trajectory import PlannerSettings

    with pytest.raises(InputError, match=r"speed_fraction = 0\.0005"):
        PlannerSettings(speed_fraction=5e-4)
    assert PlannerSettings(speed_fraction=1e-3).speed_fraction == 1e-3


@pytest.mark.parametrize(
    "argv",
    [
        ["statics", "--tensions", "4,0.5,0.5,0.5", "--payload-kg", "-1"],
        ["ik", "--theta", "5", "--phi", "0", "--payload-kg", "-1"],
        ["twin", "statics", "--tensions", "1,1,1,1", "--payload-kg", "-1"],
        ["twin", "modes", "--payload-kg", "-1"],
    ],
    ids=["statics", "ik", "twin-statics", "twin-modes"],
)
def test_negative_payload_is_refused_by_the_load(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """The load (model.statics.Load, the twin's model) refuses a negative mass; the message names the option."""
    code, _out, err = run_cli(argv, capsys)
    line = assert_refused(code, err, "--payload-kg", "-1", f"[0, {PAYLOAD_KG_MAX:g}] kg")
    assert "payload_kg =" not in line


@pytest.mark.parametrize("sub", ["statics", "modes"])
def test_twin_negative_tension(sub: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run_cli(["twin", sub, "--tensions", "-1,1,1,1"], capsys)
    assert_refused(code, err, "--tensions", "-1.0", ">= 0 N")


@pytest.mark.parametrize(
    "argv",
    [["twin", "statics", "--tensions", "1,1,1,1", "--vertebrae", "0"],
     ["twin", "errors", "--vertebrae", "201", "--out", "{d}/e"]],  # fmt: skip
    ids=["statics", "errors"],
)
def test_twin_vertebra_count(argv: list[str], tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """The design refuses the count (model.design.VERTEBRA_COUNT_MAX); the message names --vertebrae."""
    from cauto_opt.model.design import VERTEBRA_COUNT_MAX

    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    code, _out, err = run_cli(argv, capsys)
    line = assert_refused(code, err, "--vertebrae", f"[1, {VERTEBRA_COUNT_MAX}]")
    assert "vertebra_count" not in line


def test_twin_errors_step(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run_cli(["twin", "errors", "--phi-step", "400", "--out", str(tmp_path / "e")], capsys)
    assert_refused(code, err, "--phi-step", "400", "(0, 360] deg")


def test_twin_replay_log_every(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "c.csv"
    csv.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n0,10,10,10,10\n0.1,10,10,10,10\n")
    code, _out, err = run_cli(["twin", "replay", str(csv), "--out", str(tmp_path / "r"), "--log-every", "0"], capsys)
    assert_refused(code, err, "--log-every", "0", ">= 1")


STUDY = str(__import__("pathlib").Path(__file__).resolve().parents[1] / "studies" / "radius_sweep.toml")


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--workers", "0"], ["--workers", "0", ">= 1"]),
        (["--scheduler-timeout", "0.01"], ["--scheduler-timeout", "0.01", "[0.1, 600]"]),
        (["--scheduler-timeout", "1000"], ["--scheduler-timeout", "1000", "[0.1, 600]"]),
    ],
)
def test_study_run_options(argv: list[str], needles: list[str], tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """study.runner.RunOptions checks the worker count and the scheduler timeout, before any task runs."""
    code, _out, err = run_cli(["study", "run", STUDY, "--results", str(tmp_path), *argv], capsys)
    line = assert_refused(code, err, *needles)
    assert "scheduler_timeout_s" not in line
    assert not any(tmp_path.iterdir())  # nothing computed or stored


def test_run_options_refuse_for_library_callers() -> None:
    from cauto_opt.study.runner import SCHEDULER_TIMEOUT_RANGE_S, RunOptions

    with pytest.raises(InputError, match="workers"):
        RunOptions(workers=0)
    with pytest.raises(InputError, match="scheduler_timeout_s"):
        RunOptions(scheduler_timeout_s=SCHEDULER_TIMEOUT_RANGE_S[1] * 2)
    assert RunOptions(workers=1, scheduler_timeout_s=SCHEDULER_TIMEOUT_RANGE_S[0]).workers == 1


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--imu-noise-deg", "0"], ["--imu-noise-deg", "0", "> 0 deg"]),
        (["--tension-noise-n", "-0.1"], ["--tension-noise-n", "-0.1", "> 0 N"]),
        (["--imu-rate-hz", "-5"], ["--imu-rate-hz", "-5", "> 0 Hz"]),
    ],
)
def test_calibrate_plan_noise_and_rate(argv: list[str], needles: list[str], tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """calibration.advice checks the noise levels (check_noise) and the IMU rate (advise); no plan file is written."""
    out = tmp_path / "plan.csv"
    code, _out, err = run_cli(["calibrate", "plan", "--out", str(out), *argv], capsys)
    line = assert_refused(code, err, *needles)
    assert "tension_noise_N" not in line and "imu_rate_hz" not in line
    assert not out.exists()


def test_library_calibration_refuses_a_zero_noise() -> None:
    from cauto_opt.calibration.calibrate import calibrate
    from cauto_opt.calibration.problem import NoiseModel
    from cauto_opt.model.design import load_design

    with pytest.raises(InputError, match="imu_noise_deg = 0.0"):
        calibrate(load_design("larmbot"), [], [], NoiseModel(imu_deg=0.0))


def test_stream_speed_fraction(capsys: pytest.CaptureFixture[str]) -> None:
    """stream's planner settings (PlannerSettings) refuse the fraction before anything is opened."""
    from cauto_opt.analysis.trajectory.planning import SPEED_FRACTION_MIN

    code, _out, err = run_cli(["stream", "--port", "sim", "--joystick", "experiment", "--speed-fraction", "0.0005"], capsys)
    line = assert_refused(code, err, "--speed-fraction", "0.0005", f"[{SPEED_FRACTION_MIN:g}, 1]")
    assert "speed_fraction =" not in line


@pytest.mark.parametrize(("option", "value", "bound"), [("--n-theta", "1", "N_THETA_RANGE"), ("--n-phi", "2", "N_PHI_RANGE"),
                                                        ("--n-phi", "4000", "N_PHI_RANGE")])  # fmt: skip
def test_workspace_grid_size(option: str, value: str, bound: str, capsys: pytest.CaptureFixture[str]) -> None:
    """analysis.workspace.geometric_workspace checks the grid size (the CLI's copy is gone)."""
    from cauto_opt.analysis import workspace

    lo, hi = getattr(workspace, bound)
    code, _out, err = run_cli(["workspace", option, value], capsys)
    line = assert_refused(code, err, option, value, f"[{lo}, {hi}]")
    assert "n_theta =" not in line and "n_phi =" not in line


def test_library_workspace_grid_size() -> None:
    """Two directions of linspace(0, 2 pi) are the same direction: no surface (reference: the grid's definition)."""
    from cauto_opt.analysis.workspace import N_PHI_RANGE, N_THETA_RANGE, geometric_workspace
    from cauto_opt.model.design import load_design

    design = load_design("larmbot")
    with pytest.raises(InputError, match=r"n_phi = 2 "):
        geometric_workspace(design, n_theta=3, n_phi=2)
    with pytest.raises(InputError, match=r"n_theta = 2001 "):
        geometric_workspace(design, n_theta=N_THETA_RANGE[1] + 1, n_phi=5)
    assert geometric_workspace(design, n_theta=N_THETA_RANGE[0], n_phi=N_PHI_RANGE[0]).theta.shape == (2, 3)


@pytest.mark.parametrize("baud", ["0", "3000000"])
@pytest.mark.parametrize("dry", [True, False], ids=["dry-run", "flash"])
def test_firmware_baud(baud: str, dry: bool, tmp_path, monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    """drive.firmware.flash_command checks the baud rate (BAUD_RANGE); a real flash refuses it before any build."""
    from cauto_opt.drive.firmware import BAUD_RANGE

    monkeypatch.setenv("PATH", str(tmp_path))  # no toolchain, no avrdude: the baud is refused first
    monkeypatch.chdir(tmp_path)
    argv = ["firmware", "flash", "--baud", baud, "--out", str(tmp_path / "fw")]
    argv += ["--dry-run"] if dry else ["--port", "/dev/ttyACM0"]
    code, out, err = run_cli(argv, capsys)
    line = assert_refused(code, err, "--baud", baud, f"[{BAUD_RANGE[0]}, {BAUD_RANGE[1]}]")
    assert " baud =" not in line and out == ""
    assert not list((tmp_path / "fw").glob("*.hex"))  # nothing built (a real flash checked avrdude first before)


def test_library_flash_command_refuses_a_bad_baud() -> None:
    """A baud of 0 is no rate at all (avrdude would be given '-b 0')."""
    from pathlib import Path

    from cauto_opt.drive.firmware import flash_command

    with pytest.raises(InputError, match=r"baud = 0 "):
        flash_command(Path("x.hex"), "/dev/ttyACM0", baud=0)
    assert "57600" in flash_command(Path("x.hex"), "/dev/ttyACM0", baud=57600)


@pytest.mark.parametrize(
    "argv",
    [
        ["statics", "--tensions", "4,0.5,0.5,0.5", "--payload-kg", "20000"],
        ["ik", "--theta", "5", "--phi", "0", "--payload-kg", "20000"],
        ["feasible", "--theta", "5", "--phi", "0", "--payload-kg", "20000"],
        ["map", "--payload-kg", "1", "20000", "--out", "{d}/m"],
        ["trajectory", "--path", "experiment", "--payload-kg", "20000"],
        ["twin", "statics", "--tensions", "1,1,1,1", "--payload-kg", "20000"],
        ["twin", "modes", "--payload-kg", "20000"],
        ["twin", "errors", "--payload-kg", "0", "20000", "--out", "{d}/e"],
    ],
    ids=["statics", "ik", "feasible", "map", "trajectory", "twin-statics", "twin-modes", "twin-errors"],
)
def test_payload_upper_bound_is_the_models(argv: list[str], tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """The model (model.statics.check_payload_kg, PAYLOAD_KG_MAX) refuses a mass above its bound for
    every command that carries one (the CLI's own table of the bound is gone)."""
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    code, _out, err = run_cli(argv, capsys)
    line = assert_refused(code, err, "--payload-kg", "20000", f"[0, {PAYLOAD_KG_MAX:g}] kg")
    assert "payload_kg =" not in line and "payloads_kg" not in line


def test_library_load_refuses_a_mass_above_the_bound() -> None:
    """Load, LoadCase, the twin's model and a plan request refuse what the CLI refused before."""
    from cauto_opt.analysis.trajectory.commands import StaticsSettings
    from cauto_opt.analysis.wrench.problem import LoadCase
    from cauto_opt.model.design import load_design
    from cauto_opt.model.statics import Load
    from cauto_opt.twin.mjcf import twin_spec

    too_much = 2.0 * PAYLOAD_KG_MAX
    with pytest.raises(InputError, match=r"payload_kg = 20000\.0 "):
        Load(mass_kg=too_much)
    with pytest.raises(InputError, match=r"payload_kg = 20000\.0 "):
        LoadCase(payload_kg=too_much)
    with pytest.raises(InputError, match=r"payload_kg = 20000\.0 "):
        StaticsSettings(payload_kg=too_much)
    with pytest.raises(InputError, match=r"payload_kg = 20000\.0 "):
        twin_spec(load_design("larmbot"), payload_kg=too_much)
    assert Load(mass_kg=PAYLOAD_KG_MAX).mass_kg == PAYLOAD_KG_MAX


@pytest.mark.parametrize("command", [["workspace"], ["fk", "--theta", "5", "--phi", "0"]], ids=["workspace", "fk"])
def test_elongation_bound_is_the_models(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """model.statics.check_elongation states the bound (the backbone length L) in the option's mm."""
    from cauto_opt.model.design import load_design

    length_mm = 1e3 * load_design("larmbot").backbone_length_m
    code, _out, err = run_cli([*command, "--dl", "-200"], capsys)
    assert_refused(code, err, "--dl = -200", f"(-{length_mm:g}, {length_mm:g}) mm")


def test_library_workspace_refuses_an_elongation_beyond_the_backbone() -> None:
    """An elongation of -L or less is a backbone of length <= 0 (reference: the backbone's definition)."""
    from cauto_opt.analysis.workspace import geometric_workspace
    from cauto_opt.model.design import load_design

    design = load_design("larmbot")
    length_m = design.backbone_length_m
    with pytest.raises(InputError, match=rf"dl = -{length_m:g} .*\(-{length_m:g}, {length_m:g}\) m "):
        geometric_workspace(design, n_theta=3, n_phi=5, dl=-length_m)
    assert geometric_workspace(design, n_theta=3, n_phi=5, dl=-1e-3).theta.shape == (3, 5)


@pytest.mark.parametrize(("option", "value"), [("--theta-step", "0"), ("--theta-step", "16"), ("--phi-step", "0.01"),
                                               ("--phi-step", "100")])  # fmt: skip
def test_map_steps(option: str, value: str, tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """analysis.wrench.problem.check_map_steps bounds the steps; the CLI has it state them in deg."""
    import math

    from cauto_opt.analysis.wrench.problem import PHI_STEP_RANGE_RAD, THETA_STEPS_MAX
    from cauto_opt.model.design import load_design

    extent = math.degrees(load_design("larmbot").bending_angle_max_rad)
    lo, hi = (extent / THETA_STEPS_MAX, extent) if option == "--theta-step" else map(math.degrees, PHI_STEP_RANGE_RAD)
    code, _out, err = run_cli(["map", option, value, "--out", str(tmp_path / "m")], capsys)
    line = assert_refused(code, err, f"{option} = {float(value)!r}", f"[{lo:.6g}, {hi:.6g}] deg")
    assert "_step =" not in line and "rad" not in line
    assert not list((tmp_path / "m").iterdir())  # nothing computed


def test_library_map_steps_are_bounded_in_rad() -> None:
    """A direct call refuses a step finer than the bound (theta: THETA_STEPS_MAX steps across the
    bending range) naming the field, in rad; the bounds themselves pass."""
    from cauto_opt.analysis.wrench.maps import wrench_feasibility_map
    from cauto_opt.analysis.wrench.problem import PHI_STEP_RANGE_RAD, THETA_STEPS_MAX, LoadCase, check_map_steps
    from cauto_opt.model.design import load_design

    design = load_design("larmbot")
    extent = design.bending_angle_max_rad
    with pytest.raises(InputError, match=r"theta_step_rad = 1e-06 .* rad"):
        wrench_feasibility_map(design, LoadCase(), 1e-6, PHI_STEP_RANGE_RAD[1])
    with pytest.raises(InputError, match=r"phi_step_rad = 0\.0001 .* rad"):
        wrench_feasibility_map(design, LoadCase(), extent, 1e-4)
    assert check_map_steps(design, extent / THETA_STEPS_MAX, PHI_STEP_RANGE_RAD[0]) == (extent / THETA_STEPS_MAX,
                                                                                          PHI_STEP_RANGE_RAD[0])  # fmt: skip


def test_theta_options_keep_their_deg_check(capsys: pytest.CaptureFixture[str]) -> None:
    """ik, feasible (and twin --servo-deg) keep a CLI check of the angle: the library checks the same
    bound in rad and its message would show the value in rad, not the degrees the user typed. The
    CLI's bound is the library's constant in deg (not a retyped number)."""
    import math

    from cauto_opt.analysis.ik import BendingTarget
    from cauto_opt.analysis.ik.problem import THETA_INPUT_MAX_RAD
    from cauto_opt.analysis.wrench.problem import THETA_INPUT_LIMIT_RAD, check_angles

    with pytest.raises(InputError, match=r"theta = 1\.65.* rad"):  # 95 deg, stated in rad by the library
        BendingTarget(math.radians(95.0), 0.0)
    with pytest.raises(InputError, match=r"theta_rad = 3\.22.* rad"):
        check_angles(math.radians(185.0), 0.0)
    code, _out, err = run_cli(["ik", "--theta", "95", "--phi", "0"], capsys)
    assert_refused(code, err, "--theta = 95.0", f"[0, {math.degrees(THETA_INPUT_MAX_RAD):g}] deg")
    code, _out, err = run_cli(["feasible", "--theta", "185", "--phi", "0"], capsys)
    assert_refused(code, err, "--theta = '185'", f"[0, {math.degrees(THETA_INPUT_LIMIT_RAD):g}) deg")
