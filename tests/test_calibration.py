"""Calibration from twin-made logs with known, non-preset parameters.

The logs are replays of an excitation plan in the MuJoCo twin of a 2-disk chain (the fit uses the
matching ``vertebrae`` model, so the test measures the method, not the arc-vs-chain model error),
with an IMU mounted 0.8/-0.5/1.5 deg off, 0.1 deg RMS IMU noise, 0.05 N load-cell noise, a few
5 deg IMU spikes and 1 us pulse quantisation (the plan's commands are quantised pulses).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cauto_opt.calibration import calibrate_logs, read_log
from cauto_opt.calibration.dynamics import fit_free_decay, identify_first_mode
from cauto_opt.calibration.plan import PlanSettings, excitation_plan, write_plan_csv
from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.model.design import design_from_file, load_design
from cauto_opt.model.orientation import rotation_from_euler_zyx

pytest.importorskip("mujoco")

MOUNT_DEG = (0.8, -0.5, 1.5)
TRUE = {
    "bending_stiffness_Nm_per_rad": 3.2,
    "tendon_stiffness_N_per_m": 1.5e4,
    "axial_stiffness_N_per_m": 4.0e4,
    "servo_zero_offsets_deg": (90.8, 89.5, 90.4, 89.7),
    "spool_radius_m": 0.0105,
}


def _truth(name: str) -> float:
    if name.startswith("servo_zero_offsets_deg["):
        return TRUE["servo_zero_offsets_deg"][int(name[-2]) - 1]
    if name.startswith("imu_mount_"):
        return MOUNT_DEG[("roll", "pitch", "yaw").index(name.split("_")[2])]
    if name == "carried_mass_kg":
        return 0.8
    if name == "carried_com_m[3]":
        return 0.08
    if name == "torsional_stiffness_Nm_per_rad":
        return 10.0
    return TRUE[name]


@pytest.fixture(scope="module")
def prior():
    return load_design("larmbot").replace(backbone_model="vertebrae", vertebra_count=2)


@pytest.fixture(scope="module")
def logs(prior, tmp_path_factory):
    from cauto_opt.model.orientation import euler_zyx_from_rotation
    from cauto_opt.twin.replay import ReplayResult, ServoCommands, log_header, replay, write_log_csv

    d = tmp_path_factory.mktemp("calib")
    plan = excitation_plan(prior, PlanSettings(directions=4, window_s=0.6))
    true = prior.replace(**TRUE)
    res = replay(true, ServoCommands(plan.time_s, plan.servo_angles_rad), log_every=10, settle_s=0.3)
    hdr = log_header(4)
    log = res.log.copy()
    rng = np.random.default_rng(12)
    ir = [hdr.index(c) for c in ("roll_deg", "pitch_deg", "yaw_deg")]
    mount = rotation_from_euler_zyx(np.radians(MOUNT_DEG))
    for k in range(log.shape[0]):
        log[k, ir] = np.degrees(euler_zyx_from_rotation(rotation_from_euler_zyx(np.radians(log[k, ir])) @ mount))
    log[:, ir] += rng.normal(0.0, 0.1, (log.shape[0], 3))
    spikes = rng.choice(log.shape[0], 8, replace=False)
    log[spikes, ir[0]] += 5.0
    it = [hdr.index(f"tension{i + 1}_N") for i in range(4)]
    log[:, it] = np.maximum(0.0, log[:, it] + rng.normal(0.0, 0.05, (log.shape[0], 4)))
    ig = [hdr.index(c) for c in ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s")]
    log[:, ig] += rng.normal(0.0, 0.002, (log.shape[0], 3))
    path = d / "log.csv"
    write_log_csv(path, ReplayResult(log=log, summary={}, n_tendons=4))
    return {"dir": d, "log": path, "plan": plan, "true": true}


@pytest.fixture(scope="module")
def fit_tensions(prior, logs):
    return calibrate_logs(prior, [logs["log"]])


@pytest.fixture(scope="module")
def fit_imu(prior, logs):
    return calibrate_logs(prior, [logs["log"]], use_tensions=False)


def _params(res):
    return {p["name"]: p for p in res.report["parameters"]}


def test_fit_with_load_cells_recovers_parameters_within_three_se(fit_tensions):
    p = _params(fit_tensions)
    must = ["bending_stiffness_Nm_per_rad", "tendon_stiffness_N_per_m", "spool_radius_m", *[f"servo_zero_offsets_deg[{i}]" for i in range(1, 5)],
            "imu_mount_roll_deg", "imu_mount_pitch_deg", "imu_mount_yaw_deg"]  # fmt: skip
    for name in must:
        assert p[name]["determined"], (name, p[name].get("why_not"))
    errs = {}
    for name, e in p.items():
        if e["determined"]:
            errs[name] = (e["value"] - _truth(name)) / e["standard_error"]
            assert abs(errs[name]) <= 3.0, (name, e["value"], _truth(name), e["standard_error"])
    assert not p["torsional_stiffness_Nm_per_rad"]["determined"]
    rep = fit_tensions.report
    assert rep["residual_rms_after"]["imu_deg"] < 0.1 * rep["residual_rms_before"]["imu_deg"]
    assert rep["residual_rms_after"]["tension_N"] < 0.1 * rep["residual_rms_before"]["tension_N"]


def test_imu_only_flags_what_it_cannot_determine(fit_imu):
    p = _params(fit_imu)
    for name in ("axial_stiffness_N_per_m", "tendon_stiffness_N_per_m", "torsional_stiffness_Nm_per_rad", "carried_mass_kg"):
        assert not p[name]["determined"], name
        assert p[name]["value"] is None and "prior value kept" in p[name]["why_not"]
    assert p["imu_mount_yaw_deg"]["determined"]
    for name, e in p.items():
        if e["determined"]:
            assert abs(e["value"] - _truth(name)) <= 3.0 * e["standard_error"], (name, e)
    assert set(fit_imu.report["identifiability"]["undetermined"]) >= {"axial_stiffness_N_per_m", "tendon_stiffness_N_per_m"}


def test_robust_loss_survives_a_bumped_hold(prior, logs):
    """One hold's IMU offset by 1.5 deg (a knock): flagged as an outlier, estimates still within 3 SE."""
    from cauto_opt.calibration import calibrate, find_holds

    holds = find_holds(read_log(prior, logs["log"]))
    k = len(holds) // 2
    h = holds[k]
    holds[k] = type(h)(**{**h.__dict__, "imu_rad": h.imu_rad + np.radians([1.5, 0.0, 0.0])})
    res = calibrate(prior, holds, [str(logs["log"])])
    assert k in res.report["outlier_holds"]
    for name, e in _params(res).items():
        if e["determined"]:
            assert abs(e["value"] - _truth(name)) <= 3.0 * e["standard_error"], (name, e)


def test_cli_writes_a_valid_calibrated_design(logs, tmp_path, capsys):
    out = tmp_path / "cal.json"
    design_file = tmp_path / "prior.json"
    from cauto_opt.model.design import design_to_dict

    design_file.write_text(json.dumps(design_to_dict(load_design("larmbot").replace(vertebra_count=2))))
    rc = main(["calibrate", str(logs["log"]), "--design", str(design_file), "--model", "vertebrae:2", "--out", str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    d = design_from_file(out)
    assert "calibrated from log.csv" in d.sources["bending_stiffness_Nm_per_rad"]
    assert "±" in d.sources["spool_radius_m"]
    assert d.torsional_stiffness_Nm_per_rad == 10.0 and "calibrated" not in d.sources["torsional_stiffness_Nm_per_rad"]
    assert (tmp_path / "cal.report.json").is_file() and (tmp_path / "cal.residuals.png").stat().st_size > 1000
    assert data["dynamics"]["stops"] >= 3
    assert "calibrated from" in d.sources["structural_damping_ratio"]
    from cauto_opt.study.calibration_extra import standard_error_text

    assert float(standard_error_text(d.sources["structural_damping_ratio"])) == pytest.approx(data["dynamics"]["structural_damping_ratio_se"], rel=0.01)


def test_dynamics_frequency_matches_twin_modes(logs):
    from cauto_opt.twin.modes import twin_modes

    true = logs["true"]
    lg = read_log(true, logs["log"])
    dyn = identify_first_mode(true, [lg], twin_check=False)
    assert dyn.report["stops"] >= 5
    # the last stop: back to the straight pose with every tendon taut (the linearisation holds there)
    last = dyn.report["per_stop"][-1]
    cmd = lg.commands_rad[int(np.searchsorted(lg.lines, last["line"]))]
    m = twin_modes(true, servo_angles_rad=cmd).modes[0]
    assert abs(last["frequency_Hz"] - m.frequency_Hz) < 0.1 * m.frequency_Hz, (last, m.frequency_Hz)
    assert abs(last["damping_ratio"] - m.damping_ratio) < 0.35 * m.damping_ratio, (last, m.damping_ratio)


def test_free_decay_fit_on_a_known_signal():
    t = np.arange(0.0, 1.0, 0.01)
    wn, zeta = 2 * math.pi * 5.0, 0.08
    wd = wn * math.sqrt(1 - zeta**2)
    x = 0.3 * np.exp(-zeta * wn * t) * np.sin(wd * t + 0.4) + np.random.default_rng(1).normal(0, 0.002, t.size)
    f, z = fit_free_decay(t, x)
    assert f == pytest.approx(5.0, rel=0.01) and z == pytest.approx(0.08, rel=0.05)


@pytest.mark.parametrize(
    "edit, where, what",
    [
        (lambda lines: [lines[0].replace("roll_deg", "roll_rad")] + lines[1:], "line 1", "roll_rad"),
        (lambda lines: [lines[0].replace("pitch_deg,", "")] + lines[1:], "line 1", "pitch_deg"),
        (lambda lines: [lines[0].replace("time_s", "time_ms")] + lines[1:], "line 1", "time_s"),
        (lambda lines: lines[:5] + [lines[3]] + lines[5:], "line 6", "strictly increasing"),
        (lambda lines: lines[:7] + [lines[7].replace(lines[7].split(",")[1], "x", 1)] + lines[8:], "line 8", "numbers"),
    ],
)
def test_bad_logs_exit_2_naming_the_line(logs, tmp_path, capsys, edit, where, what):
    lines = logs["log"].read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(edit(lines)) + "\n")
    rc = main(["calibrate", str(bad), "--model", "vertebrae:2", "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err
    assert rc == 2
    assert where in err and what in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_out_path_checked_before_computing(logs, tmp_path, capsys):
    rc = main(["calibrate", str(logs["log"]), "--out", str(tmp_path / "missing" / "c.json")])
    assert rc == 2 and "--out" in capsys.readouterr().err


def test_plan_is_within_limits_with_holds_and_expected_errors(prior, logs, tmp_path):
    from cauto_opt.model.servo import servo_angle_limits_rad
    from cauto_opt.twin.replay import read_servo_csv

    plan = logs["plan"]
    path = write_plan_csv(tmp_path / "exc.csv", prior, plan)
    cmds = read_servo_csv(prior, path)
    lo, hi = servo_angle_limits_rad(prior)
    assert np.all(cmds.angles_rad >= lo) and np.all(cmds.angles_rad <= hi)
    dt = np.diff(cmds.time_s)
    v = np.abs(np.diff(cmds.angles_rad, axis=0)) / dt[:, None]
    assert np.max(v) <= prior.servo_max_velocity_rad_s
    # the hold outlasts the twin's sway decay to 1 %
    mode = plan.first_mode
    assert plan.settle_s >= math.log(100) / (mode["damping_ratio"] * 2 * math.pi * mode["frequency_Hz"]) - 1e-9
    holds = len(plan.hold_commands_rad)
    assert holds >= 15


@pytest.mark.slow
def test_cli_plan_reports_expected_errors(tmp_path, capsys):
    out = tmp_path / "exc.csv"
    rc = main(["calibrate", "plan", "--out", str(out), "--design", "larmbot", "--directions", "4", "--with-tensions", "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    se = data["expected"]["standard_errors"]
    assert se["bending_stiffness_Nm_per_rad"] is not None and se["torsional_stiffness_Nm_per_rad"] is None
    assert "torsional_stiffness_Nm_per_rad" in data["expected"]["undetermined"]
    assert out.read_text().splitlines()[0].startswith("time_s,servo1_deg")


def test_damping_is_mapped_stop_by_stop_at_each_pose(logs):
    """The log's twin has structural_damping_ratio 0.05; the design handed in assumes 0.08.

    Its stops hold bent, released and straight poses whose twin first modes differ (3.5-5.3 Hz), so
    mapping every stop through the twin at the first stop's pose biased the value (+11 %). Mapped
    stop by stop, the median must be within 3 of its standard errors and 4 % of the truth.
    """
    from cauto_opt.twin.modes import twin_modes

    true = logs["true"]
    lg = read_log(true, logs["log"])
    dyn = identify_first_mode(true.replace(structural_damping_ratio=0.08), [lg])
    truth = true.structural_damping_ratio
    got, se = dyn.structural_damping_ratio, dyn.structural_damping_ratio_se
    print("structural damping ratio", got, "+-", se, "truth", truth)
    stops = dyn.report["per_stop"]
    f_twin = [s["twin_mode"]["frequency_Hz"] for s in stops]
    assert max(f_twin) > 1.2 * min(f_twin)  # the stops' poses differ in their first mode
    assert all("structural_damping_ratio" in s and "excluded" in s for s in stops)
    assert se is not None and 0.0 < se < 0.1 * truth
    assert abs(got - truth) <= 3.0 * se and abs(got - truth) <= 0.04 * truth, (got, se, truth)
    assert dyn.report["structural_damping_ratio_se"] == se
    # the calibrated twin's damping at the upright pose is the true twin's there
    up_true = twin_modes(true).modes[0].damping_ratio
    assert dyn.report["twin_upright_damping_ratio"] == pytest.approx(up_true, rel=0.04)


def test_combining_stops_excludes_outliers_and_takes_the_spread():
    from cauto_opt.calibration.dynamics import combine_stops

    vals = [0.050, 0.051, 0.049, 0.0505, 0.0495, 0.052, 0.048, 0.090, 0.050]
    ratio = [1.0, 1.01, 0.99, 1.0, 1.0, 0.995, 1.005, 1.0, 0.85]
    c = combine_stops(vals, ratio)
    assert set(c.excluded) == {7, 8}
    assert "robust" in c.excluded[7] and "frequency" in c.excluded[8]
    kept = np.array(vals[:7])
    med = np.median(kept)
    assert c.value == pytest.approx(med)
    # asymptotic SE of a normal sample's median, sqrt(pi/2) sigma / sqrt(n), sigma the kept values' sample SD
    assert c.standard_error == pytest.approx(math.sqrt(math.pi / 2) * np.std(kept, ddof=1) / math.sqrt(7))
    # the rule's SE against the closed form on a large normal sample (seed 3, N(0.05, 0.003), n = 400)
    x = np.random.default_rng(3).normal(0.05, 0.003, 400)
    big = combine_stops(x)
    assert big.standard_error == pytest.approx(math.sqrt(math.pi / 2) * 0.003 / 20.0, rel=0.15)
    assert combine_stops([0.05]).standard_error is None and combine_stops([0.05]).value == 0.05
    with pytest.raises(InputError):
        combine_stops([0.05, 0.06], [1.0])


_STIFFNESSES = ("bending_stiffness_Nm_per_rad", "axial_stiffness_N_per_m", "tendon_stiffness_N_per_m")


@pytest.mark.slow
def test_plain_plan_names_what_would_determine_each_stiffness(tmp_path, capsys):
    """The plain plan (IMU only) determines no stiffness; for each it names a plan that does, and that
    plan, built, determines it by the tool's own analysis with the stated error."""
    base = ["calibrate", "plan", "--design", "larmbot", "--json"]
    assert main([*base, "--out", str(tmp_path / "plain.csv")]) == 0
    data = json.loads(capsys.readouterr().out)
    det = data["determination"]["parameters"]
    built: dict[tuple[str, ...], dict] = {}
    for name in _STIFFNESSES:
        e = det[name]
        assert data["expected"]["standard_errors"][name] is None and not e["determined"]
        assert e["determined_by"], (name, e["message"])
        best = e["determined_by"][0]
        opts = tuple(best["options"])
        assert " ".join(opts) in e["message"] and "not determined: " in e["message"]
        if opts not in built:
            assert main([*base, *opts, "--out", str(tmp_path / f"alt{len(built)}.csv")]) == 0
            built[opts] = json.loads(capsys.readouterr().out)
        se = built[opts]["expected"]["standard_errors"][name]
        assert se is not None and se == pytest.approx(best["standard_error"], rel=1e-6), (name, opts)
        assert built[opts]["determination"]["parameters"][name]["determined"]
    # k_t: no plan the tool writes determines it, with the IMU or with load cells
    kt = det["torsional_stiffness_Nm_per_rad"]
    alts = data["determination"]["alternatives"]
    assert {a["sensors"] for a in alts} == {"IMU only", "IMU + load cells"}
    assert all("torsional_stiffness_Nm_per_rad" not in a["determines"] for a in alts)
    assert not kt["determined"] and kt["determined_by"] == [] and "no plan this tool writes determines it" in kt["message"]
    # the applied torque would: the closed form for a yaw read at two holds under +-tau (regression slope
    # 1/k_t, SE sigma / (tau sqrt(2 S))) gives SE(k_t) = k_t^2 sigma / (tau sqrt(2 S))
    test = data["determination"]["torsion_test"]
    k_t = load_design("larmbot").torsional_stiffness_Nm_per_rad
    closed = k_t**2 * math.radians(0.1) / (test["torque_Nm"] * math.sqrt(2 * test["samples_per_hold"]))
    assert test["determined"] and test["standard_error"] == pytest.approx(closed, rel=0.05)
    assert f"± {test['standard_error']:.3g}" in kt["message"] and f"±{test['torque_Nm']:.3g} N m" in kt["message"]


def test_problem_rejects_wrenches_of_the_wrong_shape(prior):
    from cauto_opt.calibration.holds import Hold
    from cauto_opt.calibration.problem import CalibrationProblem

    h = Hold(source="t", start_s=0.0, end_s=1.0, first_line=2, commands_rad=np.full(4, math.radians(90.0)), imu_rad=np.zeros(3),
             imu_sd_rad=np.zeros(3), tensions_N=None, tensions_sd_N=None, samples=10)  # fmt: skip
    with pytest.raises(InputError, match=r"wrenches.*shape \(6, 2\)"):
        CalibrationProblem(prior, [h, h], wrenches=np.zeros((6, 3)))
