"""The paper's experiment from a recording: signals, Table 3, figures, bad input, calibration from a recording.

References:
* closed forms: a pure pitch oscillation ``pitch = B sin(w t)`` has body angular velocity
  ``(0, B w cos(w t), 0)`` and angular acceleration amplitude ``B w^2`` about the bending axis; a pure
  yaw oscillation ``yaw = C sin(w t)`` is torsion of amplitude C with ``alpha_z`` amplitude ``C w^2``;
* independent computations: theta = arccos(cos(roll) cos(pitch)) (the z-z entry of Rz Ry Rx) and the
  largest power with numpy on the file's own columns;
* the twin: a recording made by replaying commands in the twin must match the twin's prediction of
  the same commands (the same simulation, run again from the recorded commands);
* the round trip: the hidden plant's own parameters (k_b 1.9 N m/rad, tendons 1.5e4 N/m), which the
  host never sees, recovered by calibrate from the co-simulated recording.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cauto_opt.calibration.log import read_log
from cauto_opt.cli.main import main
from cauto_opt.errors import InputError
from cauto_opt.experiment import DerivativeFilter, analyse_log, analyse_recording, experiment_section, write_outputs
from cauto_opt.experiment.figures import FIGURES
from cauto_opt.model.design import load_design

HEADER = ["# cauto-opt recording", "# design_sha256: 0123abcd", "# firmware: cauto-fw 3.0 (test)", "# protocol: 3",
          "# port: sim", "# start_utc: 2026-01-01T00:00:00Z", "# orientation: fused on host (test: closed form)"]  # fmt: skip
COLUMNS = ["time_s", "cmd1_deg", "cmd2_deg", "cmd3_deg", "cmd4_deg", "roll_deg", "pitch_deg", "yaw_deg", "gyro_x_rad_s",
           "gyro_y_rad_s", "gyro_z_rad_s", "acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2", "bus_V", "current_A", "power_W",
           "board_time_us", "sample"]  # fmt: skip
RATE_HZ = 200.0
W = 2 * math.pi * 0.5  # 0.5 Hz oscillation [rad/s]


@pytest.fixture(scope="module")
def design():
    return load_design("larmbot")


def _closed_form(t: np.ndarray, bend_deg: float, twist_deg: float) -> dict[str, np.ndarray]:
    """pitch = B sin(w t) (bending about y), or yaw = C sin(w t) (torsion); never both (body rates are then exact)."""
    assert bend_deg == 0.0 or twist_deg == 0.0
    b, c = math.radians(bend_deg), math.radians(twist_deg)
    zero = np.zeros_like(t)
    return {"roll_deg": zero, "pitch_deg": np.degrees(b * np.sin(W * t)), "yaw_deg": np.degrees(c * np.sin(W * t)),
            "gyro_x_rad_s": zero, "gyro_y_rad_s": b * W * np.cos(W * t), "gyro_z_rad_s": c * W * np.cos(W * t)}  # fmt: skip


def write_recording(path: Path, t: np.ndarray, signals: dict[str, np.ndarray], header: list[str] = HEADER,
                    drop: tuple[str, ...] = (), t0_us: int = 0, gap_at: int | None = None,
                    columns: list[str] = COLUMNS) -> Path:  # fmt: skip
    """A recording in the contract's format: the board clock starts at ``t0_us`` (mod 2^32); a counter gap at ``gap_at``."""
    n = t.size
    cols = {c: np.full(n, 90.0) for c in ("cmd1_deg", "cmd2_deg", "cmd3_deg", "cmd4_deg")}
    cols |= {"acc_x_m_s2": np.zeros(n), "acc_y_m_s2": np.zeros(n), "acc_z_m_s2": np.full(n, 9.80665)}
    power = 5.0 + 2.0 * np.sin(0.7 * t) ** 2
    cols |= {"bus_V": np.full(n, 6.0), "current_A": power / 6.0, "power_W": power}
    cols |= {"board_time_us": (t0_us + np.round(t * 1e6)).astype(np.int64) % 2**32}
    counter = np.arange(n) + (np.arange(n) >= gap_at) * 3 if gap_at is not None else np.arange(n)
    cols |= {"sample": counter % 65536, "time_s": t, **signals}
    names = [c for c in columns if c not in drop]
    with path.open("w", encoding="utf-8", newline="") as f:
        f.write("\n".join(header) + ("\n" if header else ""))
        f.write(",".join(names) + "\n")
        for k in range(n):
            f.write(",".join(f"{cols[c][k]:.10g}" if c not in ("board_time_us", "sample") else str(int(cols[c][k])) for c in names) + "\n")
    return path


def raw_columns(path: Path) -> dict[str, np.ndarray]:
    """The file's columns read with the csv module alone (comment lines skipped): the independent reading."""
    rows = [r for r in csv.reader(path.read_text().splitlines()) if r and not r[0].startswith("#")]
    return {name: np.array([float(r[j]) for r in rows[1:]]) for j, name in enumerate(rows[0])}


@pytest.fixture(scope="module")
def bending_recording(tmp_path_factory):
    t = np.arange(0.0, 6.0, 1.0 / RATE_HZ)
    return write_recording(tmp_path_factory.mktemp("exp") / "bend.csv", t, _closed_form(t, 8.0, 0.0), t0_us=2**32 - 1_500_000, gap_at=300)


def test_read_log_keeps_the_recording_columns_and_header(design, bending_recording):
    lg = read_log(design, bending_recording)
    assert lg.is_recording
    prov = lg.provenance_dict()
    assert prov["firmware"] == "cauto-fw 3.0 (test)" and prov["protocol"] == "3" and prov["port"] == "sim"
    assert [k for k, _ in lg.provenance][:2] == ["design_sha256", "firmware"]
    raw = raw_columns(bending_recording)
    np.testing.assert_allclose(lg.power_W, raw["power_W"])
    np.testing.assert_allclose(lg.acc_m_s2[:, 2], raw["acc_z_m_s2"])
    np.testing.assert_allclose(lg.bus_V * lg.current_A, raw["power_W"], rtol=1e-9)
    assert lg.board_time_us[0] == 2**32 - 1_500_000 and lg.board_time_us[-1] < 5_000_000  # wrapped as logged


def test_closed_form_bending_gives_table3_and_accelerations(design, bending_recording):
    res = analyse_recording(design, bending_recording, model=False, twin=False)
    raw = raw_columns(bending_recording)
    theta_np = np.degrees(np.arccos(np.cos(np.radians(raw["roll_deg"])) * np.cos(np.radians(raw["pitch_deg"]))))
    row = {r.key: r for r in res.table}
    assert row["theta_deg"].recording == pytest.approx(theta_np.max(), abs=1e-6)
    assert row["dphi_deg"].recording < 1e-9
    # alpha_theta amplitude B w^2: the 50 ms quadratic window loses (w T)^2 / 40 or so, far below 1 %
    assert row["alpha_theta_rad_s2"].recording == pytest.approx(math.radians(8.0) * W**2, rel=0.01)
    assert row["alpha_z_rad_s2"].recording < 1e-9
    assert row["power_W"].recording == pytest.approx(raw["power_W"].max(), rel=1e-9)
    # the board clock wrapped once, and the counter lost 3 samples
    assert res.clock == "board_time_us" and res.lost_samples == 3
    assert res.sample_rate_hz == pytest.approx(RATE_HZ, rel=1e-6)
    # bending about y carries the pitch, about x nothing (rotation-vector components of the bending)
    np.testing.assert_allclose(res.recording.bend_y_deg, np.interp(res.recording.time_s, raw["time_s"] - raw["time_s"][0], raw["pitch_deg"]),
                               atol=1e-6)  # fmt: skip
    assert np.max(np.abs(res.recording.bend_x_deg)) < 1e-9


def test_closed_form_torsion_gives_dphi_and_alpha_z(design, tmp_path):
    t = np.arange(0.0, 4.0, 1.0 / RATE_HZ)
    p = write_recording(tmp_path / "twist.csv", t, _closed_form(t, 0.0, 1.5))
    row = {r.key: r for r in analyse_recording(design, p, model=False, twin=False).table}
    assert row["dphi_deg"].recording == pytest.approx(1.5, abs=1e-6)
    assert row["theta_deg"].recording < 1e-9
    assert row["alpha_z_rad_s2"].recording == pytest.approx(math.radians(1.5) * W**2, rel=0.01)


def test_a_longer_window_lowers_the_peak_as_the_savitzky_golay_gain_says(design, bending_recording):
    """A quadratic fit over a longer window passes less of the sine's curvature: lower peaks."""
    lg = read_log(design, bending_recording)
    peaks = [analyse_log(design, lg, DerivativeFilter(w), model=False, twin=False).table[2].recording for w in (0.05, 0.5, 1.5)]
    assert peaks[0] > peaks[1] > peaks[2]
    # independent: the filter applied to the closed-form gyro at the recording's rate
    from scipy.signal import savgol_filter

    t = np.arange(0.0, 6.0, 1.0 / RATE_HZ)
    k = DerivativeFilter(1.5).samples(1.0 / RATE_HZ)
    ref = savgol_filter(math.radians(8.0) * W * np.cos(W * t), k, 2, deriv=1, delta=1.0 / RATE_HZ, mode="interp")
    # the half window at each end (an extrapolation) is not reported
    assert peaks[2] == pytest.approx(np.max(np.abs(ref[k // 2 : -(k // 2)])), rel=1e-6)


@pytest.mark.parametrize("window_s,order", [(0.05, 2), (0.2, 3), (0.03, 1)])
def test_derivative_equals_scipy_savgol(window_s, order):
    """The numpy Savitzky-Golay derivative against scipy's own (an independent implementation), ends included."""
    from scipy.signal import savgol_filter

    from cauto_opt.experiment.signals import differentiate

    y = np.random.default_rng(3).normal(size=(300, 3))
    flt = DerivativeFilter(window_s, order)
    ref = savgol_filter(y, flt.samples(0.01), order, deriv=1, delta=0.01, axis=0, mode="interp")
    np.testing.assert_allclose(differentiate(y, 0.01, flt), ref, atol=1e-9)


def test_model_of_neutral_commands_is_straight(design, bending_recording):
    """Four equal commands at the neutral angle: the symmetric statics keep the backbone straight."""
    res = analyse_recording(design, bending_recording, model=True, twin=False)
    row = {r.key: r for r in res.table}
    assert row["theta_deg"].model < 1e-6 and row["alpha_theta_rad_s2"].model < 1e-6
    assert row["theta_deg"].recording_minus_model == pytest.approx(row["theta_deg"].recording, abs=1e-6)
    assert row["power_W"].model is None and row["power_W"].recording_minus_model is None


def test_outputs_figures_and_tables(design, bending_recording, tmp_path):
    res = analyse_recording(design, bending_recording, model=False, twin=False)
    files = write_outputs(res, tmp_path / "out")
    assert set(files["figures"]) == set(FIGURES)
    import matplotlib.image as mpimg

    for p in files["figures"].values():
        img = mpimg.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 500 and img.std() > 0.01  # drawn, not blank
    with files["table_csv"].open() as f:
        rows = {r["key"]: r for r in csv.DictReader(f)}
    assert float(rows["theta_deg"]["recording"]) == pytest.approx(res.table[0].recording, rel=1e-3)
    assert rows["theta_deg"]["paper"] == "17.95" and rows["theta_deg"]["twin"] == ""
    md = files["table_md"].read_text()
    assert md.count("\n| largest") == 5 and "Savitzky-Golay" in md
    # every Markdown table row has the header's column count (no stray '|' in a cell)
    for line in md.splitlines():
        if line.startswith("| largest"):
            assert line.count("|") == 9
    summary = json.loads(files["summary_json"].read_text())
    assert summary["provenance"]["firmware"] == "cauto-fw 3.0 (test)" and summary["lost_samples"] == 3


def test_no_power_monitor_draws_an_empty_power_figure(design, tmp_path):
    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    p = write_recording(tmp_path / "nopower.csv", t, _closed_form(t, 5.0, 0.0), drop=("bus_V", "current_A", "power_W"))
    res = analyse_recording(design, p, model=False, twin=False)
    assert res.recording.power_W is None and res.table[-1].recording is None
    assert any("no power" in n for n in res.notes)
    files = write_outputs(res, tmp_path / "out")
    assert files["figures"]["fig12_power"].stat().st_size > 0


def test_power_from_bus_voltage_and_current(design, tmp_path):
    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    p = write_recording(tmp_path / "vi.csv", t, _closed_form(t, 5.0, 0.0), drop=("power_W",))
    raw = raw_columns(p)
    res = analyse_recording(design, p, model=False, twin=False)
    assert res.table[-1].recording == pytest.approx(np.max(raw["bus_V"] * raw["current_A"]), rel=1e-9)
    assert "bus_V x current_A" in res.recording.power_kind


def test_plain_calibration_log_is_accepted_with_a_note(design, tmp_path):
    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    p = write_recording(tmp_path / "plain.csv", t, _closed_form(t, 5.0, 0.0), header=[], drop=("board_time_us", "sample"))
    res = analyse_recording(design, p, model=False, twin=False)
    assert res.clock == "time_s" and res.lost_samples is None and res.provenance == ()
    assert any("no '# cauto-opt recording' header" in n for n in res.notes)


def _edit_line(path: Path, out: Path, lineno: int, column: str, value: str) -> Path:
    lines = path.read_text().splitlines()
    header_line = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    names = lines[header_line].split(",")
    cells = lines[lineno - 1].split(",")
    cells[names.index(column)] = value
    lines[lineno - 1] = ",".join(cells)
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize("column,value,what", [
    ("power_W", "abc", "power_W"),
    ("bus_V", "inf", "bus_V"),
    ("roll_deg", "x", "numbers"),
    ("time_s", "0", "strictly increasing"),
])  # fmt: skip
def test_bad_cells_exit_2_naming_file_line_and_field(bending_recording, tmp_path, capsys, column, value, what):
    bad = _edit_line(bending_recording, tmp_path / "bad.csv", 20, column, value)
    assert main(["experiment", str(bad), "--out", str(tmp_path / "o"), "--no-twin"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv: line 20" in err and what in err and "Traceback" not in err


def test_bad_inputs_exit_2(bending_recording, tmp_path, capsys):
    # a header without the orientation
    text = bending_recording.read_text().replace("roll_deg", "roll_rad")
    (tmp_path / "units.csv").write_text(text)
    assert main(["experiment", str(tmp_path / "units.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "roll_rad" in capsys.readouterr().err
    # two of three accelerometer axes
    text = bending_recording.read_text().replace("acc_z_m_s2", "acc_q")
    (tmp_path / "acc.csv").write_text(text)
    assert main(["experiment", str(tmp_path / "acc.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "acc_z_m_s2" in capsys.readouterr().err
    # too slow to resolve the motion
    t = np.arange(0.0, 20.0, 0.5)
    slow = write_recording(tmp_path / "slow.csv", t, _closed_form(t, 5.0, 0.0))
    assert main(["experiment", str(slow), "--out", str(tmp_path / "o"), "--no-twin"]) == 2
    assert ">= 10 Hz" in capsys.readouterr().err
    # missing file, output that is a file, bad filter window
    assert main(["experiment", str(tmp_path / "none.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "RECORDING" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["experiment", str(bending_recording), "--out", str(tmp_path / "file")]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["experiment", str(bending_recording), "--out", str(tmp_path / "o"), "--accel-window-s", "0"]) == 2
    assert "--accel-window-s" in capsys.readouterr().err
    with pytest.raises(InputError, match="window"):
        DerivativeFilter(-1.0)


def test_cli_writes_everything_and_prints_json(bending_recording, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["experiment", str(bending_recording), "--out", str(out), "--no-twin", "--no-figures", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {r["key"] for r in data["table3"]} == {"theta_deg", "dphi_deg", "alpha_theta_rad_s2", "alpha_z_rad_s2", "power_W"}
    assert data["files"]["figures"] == {} and not list(out.glob("*.png"))
    assert Path(data["files"]["table_md"]).is_file() and (out / "experiment.json").is_file()
    assert main(["experiment", str(bending_recording), "--out", str(out), "--no-twin", "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "largest bending angle theta [deg]" in text and "paper 17.95" in text


# ------------------------------------------------------------------------------------------ twin


@pytest.fixture(scope="module")
def twin_recording(design, tmp_path_factory):
    """Commands circling at 25 deg of servo amplitude, replayed in the twin and written as a recording."""
    pytest.importorskip("mujoco")
    from cauto_opt.twin.replay import ServoCommands, log_header, replay

    t = np.arange(0.0, 4.0, 0.02)
    ramp = np.clip(t / 1.0, 0, 1) * np.clip((3.5 - t) / 1.0, 0, 1)
    ang = np.column_stack([math.radians(90.0) + math.radians(25.0) * ramp * np.cos(2 * np.pi * 0.5 * t - i * np.pi / 2) for i in range(4)])
    from cauto_opt.model.servo import pulse_widths_from_servo_angles, servo_angles_from_pulse_widths

    ang = servo_angles_from_pulse_widths(design, pulse_widths_from_servo_angles(design, ang, quantise=True))
    res = replay(design, ServoCommands(t, ang), settle_s=1.0, log_every=5, plan_max_samples=2)
    hdr = log_header(4)
    keep = [c for c in hdr if not c.startswith(("servo", "tip"))]
    log = res.log.copy()
    # each row carries the command in force at its instant (the last one sent at or before it)
    in_force = np.searchsorted(t, log[:, 0] + 1e-9, side="right") - 1
    log[:, [hdr.index(f"cmd{i + 1}_deg") for i in range(4)]] = np.degrees(ang[in_force])
    path = tmp_path_factory.mktemp("twinrec") / "rec.csv"
    with path.open("w") as f:
        f.write("\n".join(HEADER) + "\n" + ",".join([*keep, "power_W"]) + "\n")
        for row in log:
            f.write(",".join(f"{row[hdr.index(c)]:.10g}" for c in keep) + ",4.0\n")
    return path


def test_twin_prediction_of_a_twin_recording_matches_it(design, twin_recording, tmp_path):
    res = analyse_recording(design, twin_recording, model=True, twin=True)
    row = {r.key: r for r in res.table}
    assert row["theta_deg"].recording > 3.0
    assert abs(row["theta_deg"].recording_minus_twin) < 1e-4
    assert abs(row["alpha_theta_rad_s2"].recording_minus_twin) < 1e-3 * row["alpha_theta_rad_s2"].recording
    np.testing.assert_allclose(res.twin.theta_deg, res.recording.theta_deg, atol=1e-4)
    # the quasi-static model follows the slow circle within a degree (it lacks the sway)
    assert abs(row["theta_deg"].recording_minus_model) < 1.0
    assert row["power_W"].twin is not None and "ServoPowerModel" in res.twin.power_kind
    # at rest the model draws the four servos' quiescent current from the 6 V supply
    from cauto_opt.drive.sensors import ServoPowerModel

    pm = ServoPowerModel()
    assert res.twin.power_W[0] == pytest.approx(pm.bus([0.0] * 4, [0.0] * 4)[2], rel=1e-6)
    sec = experiment_section(twin_recording, design, tmp_path / "section")
    assert [p.name for p, _ in sec.figures] == [f"{s}.png" for s in FIGURES]
    assert all(p.is_file() for p, _ in sec.figures) and len(sec.table_rows) == 5
    assert sec.table_rows[0][3] == f"{row['theta_deg'].recording:.4g}"


# ------------------------------------------------------------------------------------------ header notes, load cells


def test_header_notes_name_the_design_and_the_plant(design, tmp_path):
    from cauto_opt.drive.record import design_sha256

    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    ours = design_sha256(design)
    same = [*HEADER[:1], f"# design_sha256: {ours}", *HEADER[2:], f"# plant_design_sha256: {ours}"]
    res = analyse_recording(design, write_recording(tmp_path / "same.csv", t, _closed_form(t, 5.0, 0.0), header=same), model=False, twin=False)
    assert res.notes == ("co-simulated recording, the plant is the design the predictions use",)
    other = [*HEADER[:1], "# design_sha256: 99aa", *HEADER[2:], "# plant_design_sha256: 77bb"]
    res = analyse_recording(design, write_recording(tmp_path / "other.csv", t, _closed_form(t, 5.0, 0.0), header=other), model=False, twin=False)
    assert any("host planned with design 99aa" in n for n in res.notes)
    assert any("plant was another design (77bb" in n for n in res.notes)


def test_tilt_at_rest_is_noted(design, tmp_path):
    """An IMU that reads 2 deg of pitch before the motion (mounting or accelerometer bias) is named."""
    t = np.arange(0.0, 3.0, 1.0 / RATE_HZ)
    sig = _closed_form(t, 0.0, 0.0)
    sig["pitch_deg"] = sig["pitch_deg"] + 2.0
    res = analyse_recording(design, write_recording(tmp_path / "tilt.csv", t, sig), model=False, twin=False)
    assert any("theta = 2 deg at rest before the motion" in n for n in res.notes)


def test_slack_load_cell_readings_slightly_below_zero_are_kept(design, tmp_path):
    """A load cell's noise and zero offset read a slack tendon a little below 0 N: kept as measured; -1 N is refused."""
    t = np.arange(0.0, 2.0, 1.0 / RATE_HZ)
    sig = _closed_form(t, 5.0, 0.0) | {f"tension{i + 1}_N": np.full(t.size, 2.0) for i in range(4)}
    sig["tension3_N"] = np.where(np.arange(t.size) == 50, -0.003, 2.0)
    cols = [*COLUMNS, "tension1_N", "tension2_N", "tension3_N", "tension4_N"]
    p = write_recording(tmp_path / "lc.csv", t, sig, columns=cols)
    sig["tension3_N"] = np.where(np.arange(t.size) == 50, -1.0, 2.0)
    bad = write_recording(tmp_path / "lc_bad.csv", t, sig, columns=cols)
    lg = read_log(design, p)
    assert lg.tensions_N[50, 2] == -0.003
    with pytest.raises(InputError, match=r"line 59 .*tension >= -0.5 N"):
        read_log(design, bad)


# ------------------------------------------------------------------------------------------ co-simulated round trip

#: The hidden plant of the round trip: k_b and the tendon stiffness the host does not know.
HIDDEN = {"bending_stiffness_Nm_per_rad": 1.9, "tendon_stiffness_N_per_m": 1.5e4}


@pytest.fixture(scope="module")
def cosim_recording(tmp_path_factory):
    """``calibrate plan --with-tensions`` streamed by ``stream --port sim`` to a board whose plant is the twin of
    the hidden design (the host plans with the prior), load cells fitted, recorded. 2-disk chains on both sides,
    as tests/test_calibration.py, so the fit measures the chain, not the arc-vs-chain model error."""
    pytest.importorskip("mujoco")
    from cauto_opt.model.design import design_to_dict

    d = tmp_path_factory.mktemp("cosim")
    prior = load_design("larmbot").replace(vertebra_count=2)
    (d / "prior.json").write_text(json.dumps(design_to_dict(prior)))
    (d / "plant.json").write_text(json.dumps(design_to_dict(prior.replace(name="hidden-plant", **HIDDEN))))
    assert main(["calibrate", "plan", "--design", str(d / "prior.json"), "--out", str(d / "plan.csv"), "--directions", "4",
                 "--window-s", "0.6", "--with-tensions"]) == 0  # fmt: skip
    assert main(["stream", "--port", "sim", "--sim", "python", "--design", str(d / "prior.json"), "--plan", str(d / "plan.csv"),
                 "--plant-design", str(d / "plant.json"), "--sim-sensors", "imu+ina+lc4", "--record", str(d / "rec.csv"),
                 "--no-realtime", "--ack-timeout", "10"]) == 0  # fmt: skip (a loaded machine delays the emulator)
    return d


def _calibrate(d: Path, recording: Path, capsys) -> dict:
    from cauto_opt.model.design import design_from_file

    capsys.readouterr()
    out = d / f"{recording.stem}.cal.json"
    rc = main(["calibrate", str(recording), "--design", str(d / "prior.json"), "--model", "vertebrae:2", "--out", str(out),
               "--plot", "none", "--no-dynamics", "--json"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    report = json.loads(capsys.readouterr().out)
    return {"design": design_from_file(out), "report": report}


@pytest.mark.slow
def test_cosim_recording_calibrates_back_the_hidden_plant(cosim_recording, capsys):
    """The round trip: hidden plant (k_b 1.9 N m/rad, tendons 1.5e4 N/m), the calibrate-plan excitation streamed to
    the co-simulated board (Python emulator, the twin of the plant as its plant, load cells) and recorded, calibrated
    back within 10 %; the report and the calibrated design carry the recording's provenance (the plant's hash)."""
    from cauto_opt.drive.record import design_sha256
    from cauto_opt.model.design import design_from_file

    res = _calibrate(cosim_recording, cosim_recording / "rec.csv", capsys)
    for name, truth in HIDDEN.items():
        assert getattr(res["design"], name) == pytest.approx(truth, rel=0.10), name
    prov = res["report"]["inputs"][0]["provenance"]
    assert prov["plant_design_sha256"] == design_sha256(design_from_file(cosim_recording / "plant.json"))
    assert prov["design_sha256"] == design_sha256(design_from_file(cosim_recording / "prior.json"))
    assert "plant_design_sha256" in res["design"].sources["calibration_inputs"]


@pytest.mark.slow
def test_experiment_of_the_cosim_recording_matches_the_twin_of_its_plant(cosim_recording, tmp_path):
    """Predicting with the plant's own design, the twin's gyro-derived accelerations and its servo-power-model power
    agree with the co-simulated board's (the same twin and power model, seen through the emulated MPU-6050 and
    INA219 with their noise and bias)."""
    from cauto_opt.model.design import design_from_file

    plant = design_from_file(cosim_recording / "plant.json")
    res = analyse_recording(plant, cosim_recording / "rec.csv")
    row = {r.key: r for r in res.table}
    assert np.mean(res.recording.power_W) == pytest.approx(np.mean(res.twin.power_W), rel=0.05)
    for key in ("alpha_theta_rad_s2", "alpha_z_rad_s2"):
        assert row[key].recording == pytest.approx(row[key].twin, rel=0.10), key
    assert "co-simulated recording, the plant is the design the predictions use" in res.notes
    assert res.lost_samples == 0 and res.clock == "board_time_us"
    assert len(write_outputs(res, tmp_path / "out")["figures"]) == 5


def test_a_board_without_imu_is_named(design, tmp_path):
    """nan orientation from a board whose handshake announced no IMU: the error names the column and the sensors."""
    t = np.arange(0.0, 1.0, 1.0 / RATE_HZ)
    sig = _closed_form(t, 0.0, 0.0) | {c: np.full(t.size, np.nan) for c in ("roll_deg", "pitch_deg", "yaw_deg")}
    p = write_recording(tmp_path / "noimu.csv", t, sig, header=[*HEADER, "# sensors: ina"])
    with pytest.raises(InputError, match=r"line 10, column roll_deg.*no IMU \(# sensors: ina\)"):
        read_log(design, p)
    p = write_recording(tmp_path / "nanimu.csv", t, sig)
    with pytest.raises(InputError, match=r"line 9, column roll_deg.*a finite number"):
        read_log(design, p)


def test_model_statics_that_do_not_converge_are_noted(design, bending_recording, monkeypatch):
    import dataclasses

    import cauto_opt.analysis.ik as ik

    real = ik.forward_statics_from_servo_angles

    def failing(*a, **k):
        r = real(*a, **k)
        return dataclasses.replace(r, converged=np.zeros_like(np.asarray(r.converged), bool))

    monkeypatch.setattr(ik, "forward_statics_from_servo_angles", failing)
    res = analyse_recording(design, bending_recording, model=True, twin=False)
    assert "the model's statics did not converge for 1 of the 1 distinct commands solved" in " ".join(res.notes)
